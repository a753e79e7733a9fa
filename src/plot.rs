//! PNG plots (plotters): the scaling study's iterations against particle spacing.

use crate::scaling::ScalingRow;
use plotters::prelude::*;
use std::path::Path;

/// Iterations vs spacing (log x), one line per solver: the paper's Fig. 3.
pub fn scaling_plot(path: &Path, rows: &[ScalingRow], title: &str) -> Result<(), String> {
    let mut solvers: Vec<&str> = Vec::new();
    for r in rows {
        if !solvers.contains(&r.solver.as_str()) {
            solvers.push(&r.solver);
        }
    }
    let (lmin, lmax) = rows.iter().fold((f64::INFINITY, 0.0f64), |(a, b), r| {
        (a.min(r.spacing), b.max(r.spacing))
    });
    let imax = rows.iter().map(|r| r.iterations).max().unwrap_or(1).max(1) as f64;
    let imin = rows
        .iter()
        .map(|r| r.iterations)
        .filter(|&i| i > 0)
        .min()
        .unwrap_or(1) as f64;
    if !(lmin.is_finite() && lmax > 0.0) {
        return Err("no rows to plot".into());
    }
    let root = BitMapBackend::new(path, (900, 620)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(64)
        .build_cartesian_2d(
            (lmin / 1.5..lmax * 1.5).log_scale(),
            (imin / 1.6..imax * 1.6).log_scale(),
        )
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("particle spacing l (m)")
        .y_desc("iterations")
        .x_label_formatter(&|v| format!("{v:.1e}"))
        .draw()
        .map_err(|e| e.to_string())?;
    for (k, s) in solvers.iter().enumerate() {
        let color = Palette99::pick(k).to_rgba();
        let mut pts: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r.solver == *s && r.iterations > 0)
            .map(|r| (r.spacing, r.iterations as f64))
            .collect();
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        chart
            .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))
            .map_err(|e| e.to_string())?
            .label(s.to_string())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 4, color.filled())))
            .map_err(|e| e.to_string())?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| e.to_string())?;
    root.present().map_err(|e| e.to_string())
}

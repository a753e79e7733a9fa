//! `sessile`: a 2D drop on a flat wall without gravity for three wetting ratios; the contact
//! angle of the cap fitted to its free surface against the flat-interface law
//! cos θ = 1 − 2(1 − r)². Each ratio runs from a square (the contact line advances) and, in
//! the full set, from a flat slab (it recedes): the wall's lattice pins the contact line, so
//! the two bracket the static angle instead of meeting it. Writes `sessile.csv` and
//! `sessile.png`.

use super::ValidationFamily;
use crate::error::MphError;
use crate::validation::capillary::{run_sessile, SessileResult};
use crate::validation::chart::Series;
use crate::validation::output::{plot, write_csv};
use crate::validation::table::{row, Row};
use std::path::Path;

/// The three wetting ratios: 60°, 90°, 119.99° by the law.
const RATIOS: [f64; 3] = [0.5, 0.2929, 0.134];
/// The slab the receding runs start from: 96 l × 11 l on the same wall.
const SLAB: [&str; 2] = ["block.0.min=[-0.024, 0.0]", "block.0.max=[0.024, 0.0055]"];
/// The advancing angle stops this far above the law at most (degrees): measured +1.5° to
/// +9.8° after 5 s (+3.2° to +15.8° after the 2 s of `--quick`, still falling).
const ADVANCING_EXCESS: f64 = 12.0;
const ADVANCING_EXCESS_QUICK: f64 = 20.0;

/// The `sessile` family.
pub struct Sessile;

fn deg(a: f64) -> String {
    format!("{a:.1}°")
}

impl ValidationFamily for Sessile {
    fn name(&self) -> &'static str {
        "sessile"
    }

    fn run(&self, quick: bool, out: &Path) -> Result<Vec<Row>, MphError> {
        let command = &self.command(quick);
        let case = "sessile drop 2D, no gravity";
        let shorter: Vec<String> = if quick {
            vec!["end_time=2.0".into()]
        } else {
            Vec::new()
        };
        let excess = if quick {
            ADVANCING_EXCESS_QUICK
        } else {
            ADVANCING_EXCESS
        };
        let mut rows = Vec::new();
        let mut runs: Vec<(&str, SessileResult)> = Vec::new();
        for r in RATIOS {
            let adv = run_sessile(r, &shorter)?;
            let res = format!(
                "r = {r:.4}, R_area = {:.0} l, l = {:.1e}, t = {:.0} s",
                adv.area_radius / adv.spacing,
                adv.spacing,
                adv.history.last().map_or(0.0, |h| h.0)
            );
            rows.push(
                row(
                    case,
                    format!(
                        "advancing θ (from a square; mean of the last fifth, spread {:.2}°)",
                        adv.angle_spread
                    ),
                    format!("law {}", deg(adv.law_angle)),
                    deg(adv.angle),
                    format!("{:+.1}°", adv.angle - adv.law_angle),
                    res.clone(),
                    command,
                )
                .within(
                    &[adv.angle - adv.law_angle],
                    -1.0,
                    excess,
                    format!("−1° to +{excess:.0}°"),
                ),
            );
            if !quick {
                let slab: Vec<String> = SLAB.iter().map(|s| s.to_string()).collect();
                let rec = run_sessile(r, &slab)?;
                rows.push(
                    row(
                        case,
                        format!(
                            "receding θ (from a 96 l × 11 l slab; still rising: spread {:.2}°)",
                            rec.angle_spread
                        ),
                        format!("law {}", deg(rec.law_angle)),
                        deg(rec.angle),
                        format!("{:+.1}°", rec.angle - rec.law_angle),
                        res.clone(),
                        command,
                    )
                    .within(
                        &[rec.angle - rec.law_angle],
                        -90.0,
                        1.0,
                        "below the law",
                    ),
                );
                runs.push(("receding", rec));
            }
            runs.push(("advancing", adv));
        }
        let mut lines = Vec::new();
        let mut series = Vec::new();
        for (start, r) in &runs {
            for &(t, a) in &r.history {
                lines.push(format!("{},{start},{t:e},{a:e}", r.ratio));
            }
            series.push(Series::line(
                format!("{start}, r = {:.3}", r.ratio),
                r.history.clone(),
            ));
        }
        for r in RATIOS {
            let theta = crate::validation::capillary::law_contact_angle(r);
            let t_end = runs
                .first()
                .and_then(|r| r.1.history.last())
                .map_or(1.0, |h| h.0);
            // The chart pairs colours only for marker series: the ratio in both labels says
            // which law line belongs to which run.
            series.push(Series::line(
                format!("law {theta:.0}° (r = {r:.3})"),
                vec![(0.0, theta), (t_end, theta)],
            ));
        }
        write_csv(
            &out.join("sessile.csv"),
            "ratio,start,time,contact_angle_deg",
            &lines,
        )?;
        plot(
            quick,
            &out.join("sessile.png"),
            "Sessile 2D drop without gravity: fitted contact angle",
            "t (s)",
            "θ (degrees)",
            &series,
        )?;
        Ok(rows)
    }
}

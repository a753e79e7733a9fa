//! Drawing one frame: the static parts (axes in mm, colour bar with label and unit) are drawn
//! once per picture or animation with `plotters`; each frame copies them, fills the particles
//! as discs straight into the pixel buffer (fast: no per-element overhead) and adds its title.
//!
//! Every colour used is one of [`palette`]'s 256, so a GIF frame maps each pixel to its exact
//! palette index (no quantisation, no flicker between frames).

use super::frame::{Extent, Frame};
use super::{Field, View};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// Levels of the continuous colour map.
pub const LUT_LEVELS: usize = 200;
/// Grey levels (from black to white): text antialiasing, axes, walls, background.
const GREY_LEVELS: usize = 32;
/// Colours of the materials (tab10 without its grey), repeated for more materials.
pub const CATEGORICAL: [[u8; 3]; 9] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [188, 189, 34],
    [23, 190, 207],
];

/// Matplotlib's viridis at 11 points (perceptually uniform, readable in grey and by the
/// colour-blind), interpolated linearly.
const VIRIDIS: [[f64; 3]; 11] = [
    [68.0, 1.0, 84.0],
    [72.0, 36.0, 117.0],
    [65.0, 68.0, 135.0],
    [53.0, 95.0, 141.0],
    [42.0, 120.0, 142.0],
    [33.0, 145.0, 140.0],
    [34.0, 168.0, 132.0],
    [68.0, 191.0, 112.0],
    [122.0, 209.0, 81.0],
    [189.0, 223.0, 38.0],
    [253.0, 231.0, 37.0],
];

fn grey(level: usize) -> [u8; 3] {
    let g = (255.0 * level as f64 / (GREY_LEVELS - 1) as f64).round() as u8;
    [g; 3]
}

pub fn lut(level: usize) -> [u8; 3] {
    let t = level as f64 / (LUT_LEVELS - 1) as f64 * (VIRIDIS.len() - 1) as f64;
    let k = (t.floor() as usize).min(VIRIDIS.len() - 2);
    let f = t - k as f64;
    let c = |j: usize| (VIRIDIS[k][j] * (1.0 - f) + VIRIDIS[k + 1][j] * f).round() as u8;
    [c(0), c(1), c(2)]
}

/// Walls: grey level 20 of 31, light enough that the fluid stands out, dark enough to see.
pub const WALL: [u8; 3] = [165, 165, 165];

/// The 256 colours of every picture: greys, material colours, the colour map, then padding.
pub fn palette() -> Vec<[u8; 3]> {
    let mut p: Vec<[u8; 3]> = (0..GREY_LEVELS).map(grey).collect();
    p.extend(CATEGORICAL);
    p.extend((0..LUT_LEVELS).map(lut));
    p.resize(256, [255, 255, 255]);
    p
}

/// Palette index of each pixel. Greys (text antialiased on white) go to the nearest grey
/// level; every other colour was drawn from the palette, so it is found exactly.
pub fn to_indices(rgb: &[u8], palette: &[[u8; 3]]) -> Vec<u8> {
    let mut exact = std::collections::HashMap::new();
    for (i, c) in palette.iter().enumerate().skip(GREY_LEVELS).rev() {
        exact.insert(*c, i as u8);
    }
    rgb.chunks_exact(3)
        .map(|c| {
            let c = [c[0], c[1], c[2]];
            if c[0] == c[1] && c[1] == c[2] {
                return (c[0] as f64 * (GREY_LEVELS - 1) as f64 / 255.0).round() as u8;
            }
            if let Some(&i) = exact.get(&c) {
                return i;
            }
            // Not drawn by us (none expected): the nearest palette colour.
            let d =
                |p: &[u8; 3]| -> i32 { (0..3).map(|k| (p[k] as i32 - c[k] as i32).pow(2)).sum() };
            (0..palette.len())
                .min_by_key(|&i| d(&palette[i]))
                .unwrap_or(0) as u8
        })
        .collect()
}

/// Everything shared by the frames of one picture: what is drawn, where, and in which colours.
pub struct Scene {
    pub field: Field,
    /// `None` in 2D.
    pub view: Option<View>,
    pub spacing: f64,
    pub time_step: f64,
    pub name: String,
    pub materials: Vec<String>,
    /// Projected bounds (m), already of the picture's aspect ratio.
    lo: [f64; 2],
    hi: [f64; 2],
    /// The slice plane y (3D, `View::Slice`).
    y_mid: f64,
    vmin: f64,
    vmax: f64,
    pub width: u32,
    pub height: u32,
    /// Plotting area in pixels: [x0, x1) × [y0, y1).
    rect: [i32; 4],
    /// Pixels per metre (the same along both axes).
    scale: f64,
    template: Vec<u8>,
}

/// Layout in pixels: margins around the plotting area and the colour bar column.
const MARGIN: i32 = 12;
const TITLE: i32 = 46;
const X_LABELS: i32 = 52;
const Y_LABELS: i32 = 72;
const BAR_COLUMN: i32 = 118;
const BAR_WIDTH: i32 = 24;
/// Largest width or height (px): a picture is held in memory, 3 bytes a pixel.
const MAX_SIDE: u32 = 8192;

impl Scene {
    /// Lays out the picture for particles within `extent`. `width` is the picture's width in
    /// pixels; without `height` it follows from the particles' aspect ratio.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        field: Field,
        view: Option<View>,
        dimension: usize,
        spacing: f64,
        time_step: f64,
        name: &str,
        materials: Vec<String>,
        extent: &Extent,
        width: u32,
        height: Option<u32>,
    ) -> Result<Scene, String> {
        let vertical = if dimension == 2 { 1 } else { 2 };
        let pad = 0.75 * spacing;
        let mut lo = [extent.lo[0] - pad, extent.lo[vertical] - pad];
        let mut hi = [extent.hi[0] + pad, extent.hi[vertical] + pad];
        if !(lo.iter().chain(&hi).all(|v| v.is_finite())) {
            return Err("no particles to draw".into());
        }
        if width > MAX_SIDE || height.is_some_and(|h| h > MAX_SIDE) {
            return Err(format!("pictures are at most {MAX_SIDE} px wide and high"));
        }
        let pw = width as i32 - BAR_COLUMN - 2 * MARGIN - Y_LABELS;
        if pw < 50 {
            return Err(format!("a width of {width} px leaves no room for the plot"));
        }
        let span = [hi[0] - lo[0], hi[1] - lo[1]];
        let ph = match height {
            Some(h) => h as i32 - TITLE - MARGIN - X_LABELS,
            None => ((pw as f64 * span[1] / span[0]).round() as i32).clamp(
                150,
                (3 * width).min(MAX_SIDE) as i32 - TITLE - MARGIN - X_LABELS,
            ),
        };
        if ph < 50 {
            return Err(format!(
                "a height of {} px leaves no room for the plot",
                ph + 110
            ));
        }
        // Equal aspect ratio: the axis with room to spare gets a wider range, centred.
        let scale = (pw as f64 / span[0]).min(ph as f64 / span[1]);
        for (k, p) in [pw, ph].into_iter().enumerate() {
            let grow = p as f64 / scale - span[k];
            lo[k] -= grow / 2.0;
            hi[k] += grow / 2.0;
        }
        let (mut vmin, mut vmax) = match field {
            Field::Material => (0.0, materials.len().saturating_sub(1) as f64),
            Field::Speed => (0.0, extent.vmax.max(0.0)),
            _ => (extent.vmin, extent.vmax),
        };
        if !(vmin.is_finite() && vmax.is_finite()) {
            (vmin, vmax) = (0.0, 1.0);
        }
        if vmax - vmin <= 1e-12 * vmax.abs().max(vmin.abs()) || vmax <= vmin {
            // A uniform field (e.g. at rest): a range around it, so the bar still reads.
            let d = if vmax.abs() > 0.0 {
                0.1 * vmax.abs()
            } else {
                1.0
            };
            if field == Field::Speed {
                vmax = vmin + d;
            } else {
                (vmin, vmax) = (vmin - d, vmax + d);
            }
        }
        let total_h = (ph + TITLE + MARGIN + X_LABELS) as u32;
        let x0 = MARGIN + Y_LABELS;
        let mut scene = Scene {
            field,
            view,
            spacing,
            time_step,
            name: name.to_string(),
            materials,
            lo,
            hi,
            // The particle layer nearest the middle: blocks are filled in layers l apart
            // from the lowest particle, and a plane between two layers would catch parts of
            // both or, once they move a little, of neither.
            y_mid: extent.lo[1] + (0.5 * (extent.hi[1] - extent.lo[1]) / spacing).round() * spacing,
            vmin,
            vmax,
            width,
            height: total_h,
            rect: [x0, TITLE, x0 + pw, TITLE + ph],
            scale,
            template: Vec::new(),
        };
        scene.template = scene
            .draw_template()
            .map_err(|e| format!("drawing failed: {e}"))?;
        Ok(scene)
    }

    /// (cx, cy, s): the point (x, vertical) in metres is at pixel (cx + x·s, cy − vertical·s).
    pub fn pixel_map(&self) -> (f64, f64, f64) {
        (
            self.rect[0] as f64 - self.lo[0] * self.scale,
            self.rect[3] as f64 + self.lo[1] * self.scale,
            self.scale,
        )
    }

    fn axis_names(&self) -> (&'static str, &'static str) {
        match self.view {
            None => ("x (mm)", "y (mm)"),
            Some(_) => ("x (mm)", "z (mm)"),
        }
    }

    /// Axes, ticks and the colour bar on a white background.
    fn draw_template(&self) -> Result<Vec<u8>, Box<dyn std::error::Error>> {
        let (w, h) = (self.width, self.height);
        let mut buf = vec![255u8; 3 * (w * h) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            let (plot_area, bar_area) = root.split_horizontally(w as i32 - BAR_COLUMN);
            let mm = |v: f64| v * 1e3;
            let (x_range, y_range) = (mm(self.hi[0] - self.lo[0]), mm(self.hi[1] - self.lo[1]));
            let (xd, yd) = (decimals(x_range / 8.0), decimals(y_range / 8.0));
            let mut chart = ChartBuilder::on(&plot_area)
                .margin_top(TITLE)
                .margin_bottom(MARGIN)
                .margin_left(MARGIN)
                .margin_right(MARGIN)
                .x_label_area_size(X_LABELS)
                .y_label_area_size(Y_LABELS)
                .build_cartesian_2d(
                    mm(self.lo[0])..mm(self.hi[0]),
                    mm(self.lo[1])..mm(self.hi[1]),
                )?;
            let (xn, yn) = self.axis_names();
            chart
                .configure_mesh()
                .disable_mesh()
                .x_desc(xn)
                .y_desc(yn)
                .x_labels(10)
                .y_labels(10)
                .label_style(("sans-serif", 15))
                .axis_desc_style(("sans-serif", 17))
                .x_label_formatter(&|v| fixed(*v, xd))
                .y_label_formatter(&|v| fixed(*v, yd))
                .draw()?;
            self.draw_bar(&bar_area)?;
            root.present()?;
        }
        Ok(buf)
    }

    /// The colour bar (continuous fields) or the legend of materials.
    fn draw_bar(
        &self,
        area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    ) -> Result<(), Box<dyn std::error::Error>> {
        let font = ("sans-serif", 15).into_font().color(&BLACK);
        if self.field == Field::Material {
            let mut y = TITLE + 10;
            area.draw(&Text::new("material", (8, y), font.clone()))?;
            for (k, name) in self.materials.iter().enumerate() {
                y += 24;
                let c = CATEGORICAL[k % CATEGORICAL.len()];
                area.draw(&Rectangle::new(
                    [(8, y), (26, y + 16)],
                    RGBColor(c[0], c[1], c[2]).filled(),
                ))?;
                area.draw(&Text::new(name.clone(), (32, y), font.clone()))?;
            }
            y += 24;
            area.draw(&Rectangle::new(
                [(8, y), (26, y + 16)],
                RGBColor(WALL[0], WALL[1], WALL[2]).filled(),
            ))?;
            area.draw(&Text::new("wall", (32, y), font))?;
            return Ok(());
        }
        let (factor, label) = self.field.display(self.vmin.abs().max(self.vmax.abs()));
        let (lo, hi) = (self.vmin * factor, self.vmax * factor);
        let dec = decimals((hi - lo) / 6.0);
        let mut chart = ChartBuilder::on(area)
            .margin_top(TITLE)
            .margin_bottom(MARGIN + X_LABELS)
            .margin_left(10)
            .set_label_area_size(LabelAreaPosition::Right, BAR_COLUMN - 10 - BAR_WIDTH)
            .build_cartesian_2d(0.0..1.0, lo..hi)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .disable_x_axis()
            .y_labels(8)
            .y_desc(label)
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 17))
            .set_tick_mark_size(LabelAreaPosition::Right, 5)
            // The space keeps the number clear of its tick mark (which would read as a minus).
            .y_label_formatter(&|v| format!(" {}", fixed(*v, dec)))
            .draw()?;
        let step = (hi - lo) / LUT_LEVELS as f64;
        chart.draw_series((0..LUT_LEVELS).map(|k| {
            let c = lut(k);
            let y0 = lo + k as f64 * step;
            Rectangle::new(
                [(0.0, y0), (1.0, y0 + step)],
                RGBColor(c[0], c[1], c[2]).filled(),
            )
        }))?;
        Ok(())
    }

    fn colour(&self, v: f64) -> [u8; 3] {
        if self.field == Field::Material {
            return CATEGORICAL[(v.max(0.0) as usize) % CATEGORICAL.len()];
        }
        let t = ((v - self.vmin) / (self.vmax - self.vmin)).clamp(0.0, 1.0);
        let t = if t.is_nan() { 0.0 } else { t };
        lut((t * (LUT_LEVELS - 1) as f64).round() as usize)
    }

    /// The picture of `frame` as RGB bytes, row-major, `width × height`.
    pub fn render(&self, frame: &Frame) -> Result<Vec<u8>, String> {
        let mut buf = self.template.clone();
        let l = self.spacing;
        let vertical = if self.view.is_none() { 1 } else { 2 };
        // What is drawn, in order: walls first, then fluid, so the fluid is never hidden
        // behind the front wall of a 3D tank; within each, far particles (large y) first.
        let mut order: Vec<usize> = (0..frame.x.len())
            .filter(|&i| match self.view {
                Some(View::Slice) => {
                    let d = frame.x[i][1] - self.y_mid;
                    (-0.5 * l..0.5 * l).contains(&d)
                }
                _ => true,
            })
            .collect();
        let depth = |i: usize| match self.view {
            Some(View::Side) => -frame.x[i][1],
            _ => 0.0,
        };
        order.sort_by(|&a, &b| {
            (!frame.wall[a])
                .cmp(&!frame.wall[b])
                .then(depth(a).total_cmp(&depth(b)))
        });
        // A disc one spacing across, plus half a pixel: small discs (fine runs, ~1 px)
        // would otherwise leave a moiré of background pixels between them.
        let r = 0.5 * l * self.scale + 0.5;
        let [rx0, ry0, rx1, ry1] = self.rect;
        // One pixel inside the plotting area, so the axis lines stay visible.
        let (cx0, cy0, cx1, cy1) = (rx0 + 1, ry0, rx1, ry1 - 1);
        let w = self.width as usize;
        let (ox, oy, _) = self.pixel_map();
        for i in order {
            let c = if frame.wall[i] {
                WALL
            } else {
                self.colour(frame.value[i])
            };
            let px = ox + frame.x[i][0] * self.scale;
            let py = oy - frame.x[i][vertical] * self.scale;
            let ya = ((py - r - 0.5).floor() as i32).max(cy0);
            let yb = ((py + r + 0.5).ceil() as i32).min(cy1);
            let xa = ((px - r - 0.5).floor() as i32).max(cx0);
            let xb = ((px + r + 0.5).ceil() as i32).min(cx1);
            for y in ya..yb {
                let dy = y as f64 + 0.5 - py;
                for x in xa..xb {
                    let dx = x as f64 + 0.5 - px;
                    if dx * dx + dy * dy <= r * r {
                        let o = 3 * (y as usize * w + x as usize);
                        buf[o..o + 3].copy_from_slice(&c);
                    }
                }
            }
        }
        self.draw_title(&mut buf, frame)
            .map_err(|e| format!("drawing failed: {e}"))?;
        Ok(buf)
    }

    fn draw_title(&self, buf: &mut [u8], frame: &Frame) -> Result<(), Box<dyn std::error::Error>> {
        let root = BitMapBackend::with_buffer(buf, (self.width, self.height)).into_drawing_area();
        let what = match (self.view, self.field) {
            (Some(View::Slice), f) => format!("{}, mid-plane slice", f.name()),
            (Some(View::Side), f) => format!("{}, side view", f.name()),
            (None, f) => f.name().to_string(),
        };
        let dt_dec = decimals(self.time_step).max(1);
        let title = format!(
            "{}: {what}, t = {:.dt_dec$} s (step {})",
            self.name, frame.time, frame.step
        );
        let style = ("sans-serif", 20)
            .into_font()
            .color(&BLACK)
            .pos(Pos::new(HPos::Center, VPos::Center));
        let centre = (self.rect[0] + self.rect[2]) / 2;
        root.draw(&Text::new(title, (centre, TITLE / 2), style))?;
        root.present()?;
        Ok(())
    }
}

/// `v` with `dec` decimals, without the minus of a value that rounds to zero ("-0.00").
pub fn fixed(v: f64, dec: usize) -> String {
    let s = format!("{v:.dec$}");
    match s.strip_prefix('-') {
        Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
        _ => s,
    }
}

/// Decimals that show a quantity of about `step` without trailing noise.
pub fn decimals(step: f64) -> usize {
    if !(step.is_finite() && step > 0.0) {
        return 0;
    }
    (-step.log10().floor()).clamp(0.0, 6.0) as usize
}

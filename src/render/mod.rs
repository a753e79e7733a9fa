//! Pictures of a run without ParaView: `mph render` (a PNG of one frame or a GIF of several)
//! and the quick-look `final.png` (and, with `[output] frame_images = true`,
//! `images/particles_<step>.png`) that `mph run` writes at its end.
//!
//! Particles are filled discs one spacing across, fluid coloured by a field, walls grey, with
//! axes in mm at equal aspect ratio and a colour bar with the field's unit. 3D runs are drawn
//! as a side view (projection onto x–z, nearest particles last) or a mid-plane slice.

pub mod draw;
mod encode;
mod frame;

pub use draw::WALL;
pub use frame::{Extent, Frame};

use crate::case::{load_case, Case};
use crate::error::{InputError, MphError, RunError};
use crate::io::run_output::{frame_files, frame_files_ending};
use crate::simulation::Simulation;
use draw::Scene;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// The quantity fluid particles are coloured by.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Field {
    Speed,
    Pressure,
    Strain,
    Material,
}

impl Field {
    pub const NAMES: [&'static str; 4] = ["speed", "pressure", "strain", "material"];

    pub fn parse(s: &str) -> Result<Field, MphError> {
        match s {
            "speed" => Ok(Field::Speed),
            "pressure" => Ok(Field::Pressure),
            "strain" => Ok(Field::Strain),
            "material" => Ok(Field::Material),
            _ => Err(input_error(
                "--field",
                format!("unknown field `{s}`; valid: {}", Field::NAMES.join(", ")),
            )),
        }
    }

    /// Whether the colours span the 1st to 99th percentile rather than min to max: pressure
    /// and strain have a few extreme values at the free surface; speed's maximum matters.
    fn robust_range(self) -> bool {
        matches!(self, Field::Pressure | Field::Strain)
    }

    pub fn name(self) -> &'static str {
        Field::NAMES[self as usize]
    }

    /// The factor from SI to the unit shown on the colour bar, and the bar's label: a unit
    /// prefix that keeps the tick labels short for values up to `max_abs`.
    fn display(self, max_abs: f64) -> (f64, String) {
        match self {
            Field::Speed if max_abs < 0.1 => (1e3, "speed |u| (mm/s)".into()),
            Field::Speed => (1.0, "speed |u| (m/s)".into()),
            Field::Pressure if max_abs >= 1e6 => (1e-6, "pressure (MPa)".into()),
            Field::Pressure if max_abs >= 1e3 => (1e-3, "pressure (kPa)".into()),
            Field::Pressure => (1.0, "pressure (Pa)".into()),
            Field::Strain if max_abs < 0.01 && max_abs > 0.0 => {
                (1e3, "volumetric strain ε (10⁻³)".into())
            }
            Field::Strain => (1.0, "volumetric strain ε (–)".into()),
            Field::Material => (1.0, "material".into()),
        }
    }
}

/// How a 3D run is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    /// All particles projected onto the x–z plane, the nearest (smallest y) drawn last.
    Side,
    /// The particles within ±l/2 of the mid-plane y = (y_min + y_max)/2.
    Slice,
}

impl View {
    pub const NAMES: [&'static str; 2] = ["side", "slice"];

    pub fn parse(s: &str) -> Result<View, MphError> {
        match s {
            "side" => Ok(View::Side),
            "slice" => Ok(View::Slice),
            _ => Err(input_error(
                "--view",
                format!("unknown view `{s}`; valid: {}", View::NAMES.join(", ")),
            )),
        }
    }
}

/// Default picture width (px).
pub const DEFAULT_WIDTH: u32 = 1000;

/// Options of `mph render`.
#[derive(Debug, Clone)]
pub struct RenderOptions {
    /// The run's output directory (with `particles.pvd`, `frames/`, `case.toml`).
    pub run_dir: PathBuf,
    pub field: String,
    /// `all`, `last`, `N,M,...` (steps) or `A:B` (steps A to B); default `last` for a PNG,
    /// `all` for a GIF.
    pub frames: Option<String>,
    /// 3D only: `side` or `slice`.
    pub view: String,
    /// `.png` (one frame) or `.gif` (an animation).
    pub out: PathBuf,
    pub width: u32,
    /// Default: from the particles' aspect ratio.
    pub height: Option<u32>,
    /// GIF frames per second.
    pub fps: f64,
}

/// What `mph render` wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Rendered {
    pub frames: usize,
    pub width: u32,
    pub height: u32,
    /// Pixel (column, row) = (⌊cx + x·s⌋, ⌊cy − y·s⌋) of a point (x, y) in 2D or (x, z) in
    /// 3D, in metres: (cx, cy, s).
    map: (f64, f64, f64),
}

impl Rendered {
    /// The pixel (column, row) of the point (x, y) in 2D or (x, z) in 3D, in metres.
    pub fn pixel_of(&self, x: f64, vertical: f64) -> (i32, i32) {
        let (cx, cy, s) = self.map;
        (
            (cx + x * s).floor() as i32,
            (cy - vertical * s).floor() as i32,
        )
    }
}

fn input_error(file: &str, message: String) -> MphError {
    MphError::Input(InputError::new(file, None, message))
}

#[derive(Clone, Copy, PartialEq)]
enum Format {
    Png,
    Gif,
}

/// The frames of a run directory: (step, path) of those listed in its `particles.pvd`.
fn run_frames(dir: &Path) -> Result<Vec<(usize, PathBuf)>, MphError> {
    let name = dir.display().to_string();
    let pvd = std::fs::read_to_string(dir.join("particles.pvd")).map_err(|e| {
        input_error(
            &name,
            format!("not a run directory (cannot read particles.pvd: {e})"),
        )
    })?;
    // A frame on disk that the .pvd does not list is debris of an earlier run (a restart
    // rewrites later frames): only listed frames are part of this run. A run on MPI ranks
    // lists `.pvtu` frames (one VTU piece per rank).
    let listed =
        |s: usize, ext: &str| pvd.contains(&format!("file=\"frames/particles_{s:06}.{ext}\""));
    let mut frames: Vec<_> = frame_files(dir)
        .into_iter()
        .filter(|(s, _)| listed(*s, "vtu"))
        .collect();
    frames.extend(
        frame_files_ending(dir, "pvtu")
            .into_iter()
            .filter(|(s, _)| listed(*s, "pvtu")),
    );
    frames.sort();
    if frames.is_empty() {
        return Err(input_error(
            &name,
            "the run has no frames (run it with output_interval > 0)".into(),
        ));
    }
    Ok(frames)
}

/// "steps 0 to 200 every 10" or the list, for messages.
fn describe_steps(steps: &[usize]) -> String {
    let n = steps.len();
    if n > 2 {
        let d = steps[1] - steps[0];
        if steps.windows(2).all(|w| w[1] - w[0] == d) {
            return format!(
                "{n} frames, steps {} to {} every {d}",
                steps[0],
                steps[n - 1]
            );
        }
    }
    let list: Vec<String> = steps.iter().map(|s| s.to_string()).collect();
    format!("{n} frame(s), steps {}", list.join(", "))
}

/// Parses `--frames` against the steps the run has; returns indices into `steps`.
fn select_frames(spec: &str, steps: &[usize]) -> Result<Vec<usize>, MphError> {
    let have = || describe_steps(steps);
    let bad = |m: String| input_error("--frames", m);
    let parse = |s: &str| {
        s.trim().parse::<usize>().map_err(|_| {
            bad(format!(
                "`{s}` is not a step number; use all, last, N,M,... or A:B ({})",
                have()
            ))
        })
    };
    match spec.trim() {
        "all" => Ok((0..steps.len()).collect()),
        "last" => Ok(vec![steps.len() - 1]),
        s if s.contains(':') => {
            let (a, b) = s.split_once(':').unwrap_or_default();
            let (a, b) = (parse(a)?, parse(b)?);
            let sel: Vec<usize> = (0..steps.len())
                .filter(|&k| (a..=b).contains(&steps[k]))
                .collect();
            if sel.is_empty() {
                return Err(bad(format!(
                    "no frame with a step in {a}:{b}; the run has {}",
                    have()
                )));
            }
            Ok(sel)
        }
        s => {
            s.split(',')
                .map(|t| {
                    let step = parse(t)?;
                    steps.iter().position(|&k| k == step).ok_or_else(|| {
                        bad(format!("no frame of step {step}; the run has {}", have()))
                    })
                })
                .collect()
        }
    }
}

/// The scene for `frames`: their common extent, from one parallel pass over them.
fn scene_of_frames(
    case: &Case,
    field: Field,
    view: View,
    frames: &[(usize, PathBuf)],
    width: u32,
    height: Option<u32>,
) -> Result<Scene, MphError> {
    let extent = frames
        .par_iter()
        .map(|(step, path)| {
            let f = Frame::read(path, *step, 0.0, field)
                .map_err(|e| input_error(&path.display().to_string(), e))?;
            Ok(Extent::of(&f, field.robust_range()))
        })
        .collect::<Result<Vec<_>, MphError>>()?
        .into_iter()
        .fold(Extent::EMPTY, Extent::merge);
    scene(case, field, view, &extent, width, height)
}

fn scene(
    case: &Case,
    field: Field,
    view: View,
    extent: &Extent,
    width: u32,
    height: Option<u32>,
) -> Result<Scene, MphError> {
    Scene::new(
        field,
        (case.dimension == 3).then_some(view),
        case.dimension,
        case.spacing,
        case.time_step,
        case.name.as_deref().unwrap_or("run"),
        case.materials.iter().map(|m| m.name.clone()).collect(),
        extent,
        width,
        height,
    )
    .map_err(|e| input_error("--width/--height", e))
}

/// `mph render`: writes `opts.out` and says what it holds.
pub fn render_run(opts: &RenderOptions) -> Result<Rendered, MphError> {
    let out_name = opts.out.display().to_string();
    let format = match opts.out.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("png") => Format::Png,
        Some(e) if e.eq_ignore_ascii_case("gif") => Format::Gif,
        _ => {
            return Err(input_error(
                &out_name,
                "--out must end in .png (one frame) or .gif (an animation)".into(),
            ))
        }
    };
    let field = Field::parse(&opts.field)?;
    let view = View::parse(&opts.view)?;
    if !(opts.fps.is_finite() && opts.fps > 0.0) {
        return Err(input_error(
            "--fps",
            format!("{} is not positive", opts.fps),
        ));
    }
    let all = run_frames(&opts.run_dir)?;
    let case = load_case(&opts.run_dir.join("case.toml"), &[])?;
    let steps: Vec<usize> = all.iter().map(|f| f.0).collect();
    let default = if format == Format::Png { "last" } else { "all" };
    let chosen = select_frames(opts.frames.as_deref().unwrap_or(default), &steps)?;
    if format == Format::Png && chosen.len() > 1 {
        return Err(input_error(
            "--frames",
            format!(
                "{} frames selected but a PNG holds one; write a .gif for an animation",
                chosen.len()
            ),
        ));
    }
    let frames: Vec<(usize, PathBuf)> = chosen.iter().map(|&k| all[k].clone()).collect();
    let scene = scene_of_frames(&case, field, view, &frames, opts.width, opts.height)?;
    let time = |step: usize| step as f64 * case.time_step;
    let render = |(step, path): &(usize, PathBuf)| -> Result<Vec<u8>, MphError> {
        let f = Frame::read(path, *step, time(*step), field)
            .map_err(|e| input_error(&path.display().to_string(), e))?;
        scene
            .render(&f)
            .map_err(|e| MphError::Run(RunError::new(e)))
    };
    let write_failed = |e: std::io::Error| {
        MphError::Run(RunError::new(format!("could not write {out_name}: {e}")))
    };
    match format {
        Format::Png => {
            let rgb = render(&frames[0])?;
            encode::write_png(&opts.out, scene.width, scene.height, &rgb).map_err(write_failed)?;
        }
        Format::Gif => {
            let delay = (100.0 / opts.fps).round().clamp(1.0, 65535.0) as u16;
            encode::write_gif(&opts.out, scene.width, scene.height, delay, &frames, render)
                .map_err(|e| match e {
                    encode::GifError::Frame(e) => e,
                    encode::GifError::Io(e) => write_failed(e),
                })?;
        }
    }
    Ok(Rendered {
        frames: frames.len(),
        width: scene.width,
        height: scene.height,
        map: scene.pixel_map(),
    })
}

/// The pictures `mph run` writes at its end: `final.png` of the state the run ended with
/// and, with `[output] frame_images = true`, `images/particles_<step>.png` of every frame
/// (one colour range and one set of axes for all of them). A failure here is a warning, not
/// a failed run: the simulation's results are what matter.
pub fn after_run<const D: usize>(sim: &Simulation<D>, case: &Case, out_dir: &Path) {
    after_run_of(&Frame::of_simulation(sim, Field::Speed), case, out_dir);
}

/// [`after_run`] of the final state as a [`Frame`] of the speed (a run on MPI ranks gathers
/// it on rank 0).
pub fn after_run_of(frame: &Frame, case: &Case, out_dir: &Path) {
    let field = Field::Speed;
    let path = out_dir.join("final.png");
    let result = scene(
        case,
        field,
        View::Side,
        &Extent::of(frame, field.robust_range()),
        DEFAULT_WIDTH,
        None,
    )
    .map_err(|e| e.to_string())
    .and_then(|s| {
        let rgb = s.render(frame)?;
        encode::write_png(&path, s.width, s.height, &rgb).map_err(|e| e.to_string())
    });
    if let Err(e) = result {
        eprintln!(
            "mph: warning: could not write the quick-look picture {}: {e} (the simulation \
             results are complete)",
            path.display()
        );
    }
    if case.output.frame_images {
        if let Err(e) = frame_images(case, field, out_dir) {
            eprintln!(
                "mph: warning: could not write the frame images in {}: {e} (the simulation \
                 results are complete)",
                out_dir.join("images").display()
            );
        }
    }
}

fn frame_images(case: &Case, field: Field, out_dir: &Path) -> Result<(), String> {
    let frames = run_frames(out_dir).map_err(|e| e.to_string())?;
    let scene = scene_of_frames(case, field, View::Side, &frames, DEFAULT_WIDTH, None)
        .map_err(|e| e.to_string())?;
    let dir = out_dir.join("images");
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    frames.par_iter().try_for_each(|(step, path)| {
        let f = Frame::read(path, *step, *step as f64 * case.time_step, field)?;
        let rgb = scene.render(&f)?;
        let png = dir.join(format!("particles_{step:06}.png"));
        encode::write_png(&png, scene.width, scene.height, &rgb).map_err(|e| e.to_string())
    })
}

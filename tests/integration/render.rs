//! Pictures of a run: the quick-look `final.png` of `mph run`, `[output] frame_images`, and
//! `mph render` (PNG and GIF), their pixels, and the errors of `mph render`.

use crate::common;
use crate::common::mph;
use mph::render::{render_run, RenderOptions, WALL};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// A tiny 2D dam break (l = 2 mm, 10 steps), frames at steps 0, 5 and 10.
fn tiny_run() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let out = common::temp_dir("render", "tiny");
        let o = mph(&[
            "run",
            &common::shipped_case("dam_break_2d.toml"),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
            "--set",
            "spacing=2e-3",
            "--set",
            "time_step=2e-3",
            "--set",
            "end_time=0.02",
            "--set",
            "output_interval=0.01",
            "--set",
            "output.frame_images=true",
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        out
    })
}

/// Decodes a PNG: (width, height, RGB bytes).
fn read_png(path: &Path) -> (u32, u32, Vec<u8>) {
    let decoder = png::Decoder::new(std::fs::File::open(path).unwrap());
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

fn pixel(rgb: &[u8], width: u32, (x, y): (i32, i32)) -> [u8; 3] {
    let o = 3 * (y as usize * width as usize + x as usize);
    [rgb[o], rgb[o + 1], rgb[o + 2]]
}

fn options(dir: &Path, out: &Path) -> RenderOptions {
    RenderOptions {
        run_dir: dir.to_path_buf(),
        field: "speed".into(),
        frames: None,
        view: "side".into(),
        out: out.to_path_buf(),
        width: 800,
        height: None,
        fps: 10.0,
    }
}

#[test]
fn run_writes_the_quick_look_and_the_frame_images() {
    let dir = tiny_run();
    let (w, h, _) = read_png(&dir.join("final.png"));
    assert_eq!(w, 1000, "default width");
    assert!(h > 300 && h < 1000, "height from the aspect ratio: {h}");
    for step in [0, 5, 10] {
        let path = dir.join(format!("images/particles_{step:06}.png"));
        let (w2, h2, _) = read_png(&path);
        assert_eq!((w2, h2), (w, h), "{}", path.display());
    }
    assert_eq!(std::fs::read_dir(dir.join("images")).unwrap().count(), 3);
}

#[test]
fn png_pixels_show_walls_fluid_and_background_where_they_are() {
    let dir = tiny_run();
    let out = common::temp_dir("render", "pixels").with_extension("png");
    let mut opts = options(dir, &out);
    opts.frames = Some("0".into());
    let r = render_run(&opts).unwrap();
    let (w, h, rgb) = read_png(&out);
    assert_eq!((w, h), (800, r.height));
    assert_eq!(r.frames, 1);
    // At t = 0 (l = 2 mm, walls 8 mm thick): a floor particle at (31, -1) mm, a fluid
    // particle at (11, 11) mm, and empty space at (40, 35) mm above the floor.
    assert_eq!(
        pixel(&rgb, w, r.pixel_of(0.031, -0.001)),
        WALL,
        "wall is grey"
    );
    let fluid = pixel(&rgb, w, r.pixel_of(0.011, 0.011));
    assert!(
        fluid[0] != fluid[1] || fluid[1] != fluid[2],
        "fluid is coloured, not grey: {fluid:?}"
    );
    assert_eq!(
        pixel(&rgb, w, r.pixel_of(0.040, 0.035)),
        [255; 3],
        "background"
    );
    // Equal aspect ratio: 10 mm are as many pixels along x as along y.
    let (a, b) = (r.pixel_of(0.0, 0.0), r.pixel_of(0.01, 0.01));
    assert!(((b.0 - a.0) - (a.1 - b.1)).abs() <= 1, "{a:?} {b:?}");
}

#[test]
fn requested_height_is_kept() {
    let out = common::temp_dir("render", "height").with_extension("png");
    let mut opts = options(tiny_run(), &out);
    opts.height = Some(500);
    opts.field = "pressure".into();
    render_run(&opts).unwrap();
    assert_eq!(read_png(&out).0, 800);
    assert_eq!(read_png(&out).1, 500);
}

#[test]
fn gif_has_the_requested_frames_and_is_thread_independent() {
    let dir = tiny_run();
    let base = common::temp_dir("render", "gif");
    std::fs::create_dir_all(&base).unwrap();
    let count = |path: &Path| {
        let mut opts = gif::DecodeOptions::new();
        opts.set_color_output(gif::ColorOutput::Indexed);
        let mut d = opts.read_info(std::fs::File::open(path).unwrap()).unwrap();
        let mut n = 0;
        while d.read_next_frame().unwrap().is_some() {
            n += 1;
        }
        (n, d.width())
    };
    for (spec, n) in [("all", 3), ("0,10", 2), ("5:10", 2), ("last", 1)] {
        let out = base.join(format!("{}.gif", spec.replace([',', ':'], "_")));
        let o = mph(&[
            "render",
            dir.to_str().unwrap(),
            "--frames",
            spec,
            "--out",
            out.to_str().unwrap(),
            "--width",
            "640",
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert_eq!(count(&out), (n, 640), "--frames {spec}");
    }
    // A GIF of one frame is its PNG: colours exact (the palette holds every colour drawn),
    // greys (antialiased text) to the nearest of the palette's 32 levels.
    let png = base.join("last.png");
    let o = mph(&[
        "render",
        dir.to_str().unwrap(),
        "--frames",
        "10",
        "--out",
        base.join("range.gif").to_str().unwrap(),
        "--width",
        "640",
    ]);
    assert!(o.status.success());
    let mut opts = options(dir, &png);
    opts.width = 640;
    opts.frames = Some("0:10".into());
    assert!(render_run(&opts).is_err(), "a PNG holds one frame");
    opts.frames = Some("10".into());
    let r = render_run(&opts).unwrap();
    let (_, _, rgb) = read_png(&png);
    let mut gopts = gif::DecodeOptions::new();
    gopts.set_color_output(gif::ColorOutput::RGBA);
    let mut d = gopts
        .read_info(std::fs::File::open(base.join("range.gif")).unwrap())
        .unwrap();
    let mut last = Vec::new();
    while let Some(f) = d.read_next_frame().unwrap() {
        assert_eq!((f.width as u32, f.height as u32), (640, r.height));
        last = f.buffer.to_vec();
    }
    let last_rgb: Vec<u8> = last
        .chunks_exact(4)
        .flat_map(|p| [p[0], p[1], p[2]])
        .collect();
    assert_eq!(last_rgb.len(), rgb.len());
    for (g, p) in last_rgb.chunks_exact(3).zip(rgb.chunks_exact(3)) {
        if p[0] == p[1] && p[1] == p[2] {
            assert!((g[0] as i32 - p[0] as i32).abs() <= 4 && g[0] == g[1] && g[1] == g[2]);
        } else {
            assert_eq!(g, p, "a colour of the PNG is not exact in the GIF");
        }
    }
    let one = base.join("one_thread.gif");
    let o = mph(&[
        "--threads",
        "1",
        "render",
        dir.to_str().unwrap(),
        "--out",
        one.to_str().unwrap(),
        "--width",
        "640",
    ]);
    assert!(o.status.success());
    assert_eq!(
        std::fs::read(&one).unwrap(),
        std::fs::read(base.join("all.gif")).unwrap(),
        "same bytes with 1 thread"
    );
}

/// Runs `mph render` expecting exit 2 with a message containing every `needle`.
fn refused(args: &[&str], needles: &[&str]) {
    let o = mph(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    for n in needles {
        assert!(err.contains(n), "{args:?}: `{n}` not in: {err}");
    }
}

#[test]
fn bad_requests_exit_2_and_say_why() {
    let dir = tiny_run().to_str().unwrap().to_string();
    let out = common::temp_dir("render", "bad");
    std::fs::create_dir_all(&out).unwrap();
    let png = out.join("x.png").display().to_string();
    let not_a_run = out.display().to_string();
    refused(
        &["render", &not_a_run, "--out", &png],
        &[&not_a_run, "not a run directory", "particles.pvd"],
    );
    refused(
        &["render", &dir, "--field", "density", "--out", &png],
        &[
            "unknown field `density`",
            "speed, pressure, strain, material",
        ],
    );
    refused(
        &["render", &dir, "--frames", "7", "--out", &png],
        &["no frame of step 7", "3 frames, steps 0 to 10 every 5"],
    );
    refused(
        &["render", &dir, "--frames", "20:30", "--out", &png],
        &["steps 0 to 10 every 5"],
    );
    refused(
        &["render", &dir, "--frames", "all", "--out", &png],
        &["3 frames selected", ".gif"],
    );
    refused(
        &[
            "render",
            &dir,
            "--out",
            &out.join("x.jpg").display().to_string(),
        ],
        &[".png", ".gif"],
    );
    refused(
        &["render", &dir, "--view", "top", "--out", &png],
        &["unknown view `top`", "side, slice"],
    );
    refused(
        &["render", &dir, "--width", "100000", "--out", &png],
        &["at most 8192 px"],
    );
    assert!(!out.join("x.png").exists(), "nothing written");
}

#[test]
fn a_failed_quick_look_warns_but_the_run_succeeds() {
    let out = common::temp_dir("render", "nopicture");
    // A directory where final.png should go: the picture cannot be written.
    std::fs::create_dir_all(out.join("final.png")).unwrap();
    let o = mph(&[
        "run",
        &common::shipped_case("dam_break_2d.toml"),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--set",
        "spacing=2e-3",
        "--set",
        "time_step=2e-3",
        "--set",
        "end_time=0.004",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("warning: could not write the quick-look picture"),
        "{err}"
    );
    assert!(out.join("summary.json").exists());
}

#[test]
fn three_d_runs_render_as_side_view_and_slice() {
    let out = common::temp_dir("render", "3d");
    let o = mph(&[
        "run",
        &common::shipped_case("dam_break_3d.toml"),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--set",
        "spacing=4e-3",
        "--set",
        "time_step=4e-3",
        "--set",
        "end_time=0.008",
        "--set",
        "output_interval=0.004",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for view in ["side", "slice"] {
        let png = out.join(format!("{view}.png"));
        let mut opts = options(&out, &png);
        opts.view = view.into();
        opts.frames = Some("0".into());
        let r = render_run(&opts).unwrap();
        let (w, _, rgb) = read_png(&png);
        // Fluid block x, z in [0, 20] mm; l = 4 mm: a fluid particle centre at (10, 10) mm
        // (layers at 2, 6, 10, ...), and (30, 30) mm is empty.
        let fluid = pixel(&rgb, w, r.pixel_of(0.010, 0.010));
        assert!(
            fluid[0] != fluid[1] || fluid[1] != fluid[2],
            "{view}: {fluid:?}"
        );
        assert_eq!(pixel(&rgb, w, r.pixel_of(0.030, 0.030)), [255; 3], "{view}");
    }
}

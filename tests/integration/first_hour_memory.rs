//! A user's first hour: the memory pre-flight (estimate by component against the measured
//! peak, refusal before anything is written) and overlapping blocks (refused, or merged on
//! request), all through the `mph` binary.

use crate::common::{mph, shipped_case, temp_dir};

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn summary(dir: &std::path::Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    serde_json::from_str(&text).expect("valid JSON")
}

/// Runs a shipped dam break for `steps` steps at spacing `l` (Δt = l · 1 s/m, as the cases)
/// and returns estimated_memory_mb / peak_rss_mb from its summary.
fn estimate_over_peak(case: &str, l: f64, steps: usize, name: &str) -> f64 {
    let out = temp_dir("first-hour", name);
    let o = mph(&[
        "run",
        &shipped_case(case),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--set",
        &format!("spacing={l:e}"),
        "--set",
        &format!("time_step={l:e}"),
        "--set",
        &format!("end_time={:e}", l * steps as f64),
    ]);
    assert!(o.status.success(), "run failed: {}", stderr(&o));
    let s = summary(&out);
    let est = s["estimated_memory_mb"]
        .as_f64()
        .expect("estimated_memory_mb");
    let peak = s["peak_rss_mb"].as_f64().expect("peak_rss_mb");
    // The 2D case assembles A; the 3D case is matrix-free and must not report a count of 0.
    let expected_operator = if case.contains("3d") {
        "matrix-free"
    } else {
        "assembled"
    };
    assert_eq!(s["operator"], expected_operator, "{s}");
    match expected_operator {
        "assembled" => assert!(s["matrix_blocks"].as_u64().unwrap() > 0, "{s}"),
        _ => assert!(s["matrix_blocks"].is_null(), "{s}"),
    }
    let _ = std::fs::remove_dir_all(&out);
    // Large enough that the process's fixed ~7 MB is a few per cent of the peak.
    assert!(
        peak > 100.0,
        "case too small to test the estimate: peak {peak} MB"
    );
    est / peak
}

/// The band the estimate must stay in: at most 25 % low (a refusal threshold must not let
/// an OOM kill through), at most 50 % high (it must not refuse cases that fit).
const BAND: (f64, f64) = (0.75, 1.5);

#[test]
fn estimate_matches_the_peak_rss_of_a_2d_run() {
    // 25,600 fluid particles, ~185 MB, two steps.
    let ratio = estimate_over_peak("dam_break_2d.toml", 1.25e-4, 2, "rss2d");
    assert!(
        (BAND.0..=BAND.1).contains(&ratio),
        "2D estimate / peak RSS = {ratio:.2}, outside {BAND:?}"
    );
}

#[test]
fn estimate_matches_the_peak_rss_of_a_3d_run() {
    // 15,625 fluid and ~18,000 wall particles, ~140 MB with the matrix-free operator of the
    // shipped case, one step.
    let ratio = estimate_over_peak("dam_break_3d.toml", 8e-4, 1, "rss3d");
    assert!(
        (BAND.0..=BAND.1).contains(&ratio),
        "3D estimate / peak RSS = {ratio:.2}, outside {BAND:?}"
    );
}

#[test]
fn a_case_that_does_not_fit_is_refused_naming_the_spacing_that_would() {
    let out = temp_dir("first-hour", "refuse-memory");
    let o = mph(&[
        "run",
        &shipped_case("dam_break_2d.toml"),
        "--out",
        out.to_str().unwrap(),
        "--set",
        "spacing=1e-6",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    for part in [
        "spacing",
        "GB",
        "available",
        "would fit",
        "neighbours",
        "operator",
    ] {
        assert!(e.contains(part), "message lacks {part:?}: {e}");
    }
    assert!(!out.exists(), "nothing may be written before the refusal");
}

/// The shipped 2D dam break with its floor reaching under the left wall: the 4×4 corner
/// is filled by both walls.
fn corner_case(extra: &str) -> String {
    let text = std::fs::read_to_string(shipped_case("dam_break_2d.toml")).unwrap();
    let text = text.replace(
        "min = [0.0, \"-t\"]\nmax = [0.06, 0.0]",
        "min = [\"-t\", \"-t\"]\nmax = [0.06, 0.0]",
    );
    assert!(
        text.contains("min = [\"-t\", \"-t\"]\nmax = [0.06, 0.0]"),
        "floor found"
    );
    format!("{extra}\n{text}")
}

fn run_text(text: &str, name: &str) -> (std::process::Output, std::path::PathBuf) {
    let dir = temp_dir("first-hour", name);
    std::fs::create_dir_all(&dir).unwrap();
    let case = dir.join("case.toml");
    std::fs::write(&case, text).unwrap();
    let out = dir.join("out");
    let o = mph(&[
        "run",
        case.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--set",
        "end_time=1e-3",
        "--set",
        "output_interval=0",
    ]);
    (o, out)
}

#[test]
fn overlapping_wall_blocks_are_refused_naming_both() {
    let (o, out) = run_text(&corner_case(""), "overlap-refuse");
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    for part in [
        "block.1",
        r#"wall block 1 ("left wall") overlaps wall block 2 ("floor")"#,
        "16 particle(s)",
        "in the box [-0.0035",
        r#"overlap = "merge""#,
    ] {
        assert!(e.contains(part), "message lacks {part:?}: {e}");
    }
    assert!(!out.exists(), "nothing may be written");
}

#[test]
fn merge_keeps_one_particle_per_position() {
    let (o, out) = run_text(&corner_case("overlap = \"merge\""), "overlap-merge");
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("dropped 16 particle(s)"),
        "{}",
        stderr(&o)
    );
    let s = summary(&out);
    // Left wall 4 × 44 and floor 64 × 4 layers share the 4 × 4 corner: 432 − 16.
    assert_eq!(s["n_wall"].as_u64(), Some(416));
    assert_eq!(s["n_fluid"].as_u64(), Some(400));
}

#[test]
fn adjacent_blocks_are_accepted() {
    // The shipped walls touch (facing layers 1 spacing apart); a third wall block whose box
    // overlaps the floor's by 0.3 spacings has its particles 0.7 spacings from the floor's.
    let text = std::fs::read_to_string(shipped_case("dam_break_2d.toml")).unwrap();
    let text = format!(
        "overlap = \"refuse\"\n{text}\n[[block]]\nname = \"extension\"\nkind = \"wall\"\n\
         material = \"fluid\"\nmin = [0.0597, \"-t\"]\nmax = [0.08, 0.0]\n"
    );
    let (o, out) = run_text(&text, "adjacent");
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(&out);
    assert_eq!(s["n_wall"].as_u64(), Some(176 + 240 + 20 * 4));
}

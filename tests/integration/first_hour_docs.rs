//! A user's first hour: the documentation stands alone in a clone (no link or path leaves the
//! repository, every relative link resolves, every `#anchor` names a heading), and
//! `mph validate` writes to a scratch directory, gives a verdict and marks quick runs.

use crate::common;

use std::collections::HashMap;
use std::path::{Component, Path, PathBuf};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Every file of `dir` (recursively) whose name ends in one of `exts` ("" = any).
fn files_under(dir: &Path, exts: &[&str], out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<PathBuf> = entries.flatten().map(|e| e.path()).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            files_under(&p, exts, out);
        } else {
            let name = p.file_name().unwrap().to_string_lossy().to_string();
            if exts.iter().any(|e| name.ends_with(e)) {
                out.push(p);
            }
        }
    }
}

/// README.md, docs/*.md, src/**/*.rs, tests/**/*.rs, cases/** (text files).
fn scanned_files() -> Vec<PathBuf> {
    let r = root();
    let mut files = vec![r.join("README.md")];
    let mut docs = Vec::new();
    files_under(&r.join("docs"), &[".md"], &mut docs);
    // docs/*.md only: docs/validation/ holds generated CSV and PNG files.
    files.extend(
        docs.into_iter()
            .filter(|p| p.parent() == Some(&r.join("docs"))),
    );
    files_under(&r.join("src"), &[".rs"], &mut files);
    files_under(&r.join("tests"), &[".rs"], &mut files);
    files_under(&r.join("cases"), &[""], &mut files);
    files
}

/// `path` with `.` and `..` folded, or None if `..` climbs above the filesystem root.
fn normalize(path: &Path) -> Option<PathBuf> {
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::ParentDir => {
                if !out.pop() {
                    return None;
                }
            }
            Component::CurDir => {}
            other => out.push(other),
        }
    }
    Some(out)
}

/// Targets of the markdown links `[text](target)` in `text`, outside fenced code blocks.
fn markdown_links(text: &str) -> Vec<String> {
    let mut links = Vec::new();
    let mut fenced = false;
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if fenced {
            continue;
        }
        let mut rest = line;
        while let Some(i) = rest.find("](") {
            let after = &rest[i + 2..];
            match after.find(')') {
                Some(j) => {
                    links.push(after[..j].trim().to_string());
                    rest = &after[j..];
                }
                None => break,
            }
        }
    }
    links
}

/// GitHub's anchors of the headings of a markdown file (duplicates get -1, -2, …).
fn anchors(text: &str) -> Vec<String> {
    let mut seen: HashMap<String, usize> = HashMap::new();
    let mut out = Vec::new();
    let mut fenced = false;
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            fenced = !fenced;
            continue;
        }
        if fenced || !line.starts_with('#') {
            continue;
        }
        let title = line.trim_start_matches('#').trim();
        let slug: String = title
            .to_lowercase()
            .chars()
            .filter_map(|c| match c {
                ' ' => Some('-'),
                '-' | '_' => Some(c),
                c if c.is_alphanumeric() => Some(c),
                _ => None,
            })
            .collect();
        let n = seen.entry(slug.clone()).or_insert(0);
        out.push(if *n == 0 {
            slug.clone()
        } else {
            format!("{slug}-{n}")
        });
        *n += 1;
    }
    out
}

/// Path-like tokens starting with `../` in any text (code comments, string literals, links).
fn parent_paths(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let bytes = text.as_bytes();
    let mut i = 0;
    while let Some(k) = text[i..].find("../") {
        let start = i + k;
        // Only the start of a token: a chain of parent steps counts once.
        let boundary = start == 0 || !matches!(bytes[start - 1], b'.' | b'/');
        let end = text[start..]
            .find(|c: char| !(c.is_alphanumeric() || "._-/".contains(c)))
            .map_or(text.len(), |e| start + e);
        if boundary {
            out.push(text[start..end].to_string());
        }
        i = end.max(start + 3);
    }
    out
}

// No link or path in the documentation, the code, the tests or the cases leaves the
// repository, and every relative markdown link of README.md and docs/*.md resolves to a file
// (and its #anchor to a heading of that file).
#[test]
fn no_link_or_path_leaves_the_repository_and_every_link_resolves() {
    let r = root();
    // Spelled in pieces so that this file does not match itself.
    let outside = [
        concat!("shared", "/docs"),
        concat!("..", "/shared"),
        concat!("/work", "/"),
    ];
    let mut problems = Vec::new();
    let files = scanned_files();
    assert!(files.len() > 50, "scanned only {} files", files.len());
    for file in &files {
        let Ok(text) = std::fs::read_to_string(file) else {
            continue; // binary
        };
        let rel = file.strip_prefix(&r).unwrap().display().to_string();
        let dir = file.parent().unwrap();
        for pat in outside {
            if text.contains(pat) {
                problems.push(format!("{rel}: mentions `{pat}`"));
            }
        }
        for p in parent_paths(&text) {
            let inside = normalize(&dir.join(&p)).is_some_and(|n| n.starts_with(&r));
            if !inside {
                problems.push(format!("{rel}: `{p}` leaves the repository"));
            }
        }
        if !rel.ends_with(".md") {
            continue;
        }
        for link in markdown_links(&text) {
            if link.starts_with("http://")
                || link.starts_with("https://")
                || link.starts_with("mailto:")
            {
                continue;
            }
            if link.starts_with('/') || link.starts_with("file:") || link.contains(":\\") {
                problems.push(format!("{rel}: absolute link `{link}`"));
                continue;
            }
            let (path_part, anchor) = match link.split_once('#') {
                Some((p, a)) => (p, Some(a)),
                None => (link.as_str(), None),
            };
            let target = if path_part.is_empty() {
                file.clone()
            } else {
                match normalize(&dir.join(path_part)) {
                    Some(t) if t.starts_with(&r) => t,
                    _ => {
                        problems.push(format!("{rel}: link `{link}` leaves the repository"));
                        continue;
                    }
                }
            };
            if !target.exists() {
                problems.push(format!("{rel}: link `{link}` points to a missing file"));
                continue;
            }
            if let Some(a) = anchor {
                if target.extension().is_some_and(|e| e == "md") {
                    let t = std::fs::read_to_string(&target).unwrap();
                    if !anchors(&t).iter().any(|h| h == a) {
                        problems.push(format!("{rel}: link `{link}`: no heading #{a}"));
                    }
                }
            }
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

// The scanner itself: it sees a link that leaves, a missing file and a wrong anchor.
#[test]
fn the_link_scanner_finds_what_it_looks_for() {
    // Paths that stay inside when read from tests/ (this file is scanned too).
    let text = "see [a](../x.md), [b](cli.md#exit-codes)\n```\n[c](skipped.md)\n```\n";
    assert_eq!(markdown_links(text), vec!["../x.md", "cli.md#exit-codes"]);
    assert_eq!(
        parent_paths("include_str!(\"../cases/a.toml\")"),
        vec!["../cases/a.toml"]
    );
    let heads =
        anchors("# Title\n## 5.5 The linear system\n## `mph run`\n```\n# not\n```\n## Title");
    assert_eq!(
        heads,
        vec!["title", "55-the-linear-system", "mph-run", "title-1"]
    );
    let escaping = root().join("docs").join("..").join("..").join("elsewhere");
    assert!(normalize(&escaping).is_some_and(|p| !p.starts_with(root())));
}

// The README tells a new user how to install and keeps the two quick-start commands CI runs.
#[test]
fn readme_says_how_to_install_and_keeps_the_quick_start() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    for needle in [
        "## Install",
        "cargo install --path .",
        "target/release/mph",
        "cargo run --release -- run cases/dam_break_2d.toml\n",
        "cargo test --release\n",
        "(docs/cli.md)",
        "(docs/method.md)",
    ] {
        assert!(readme.contains(needle), "README.md lacks `{needle}`");
    }
    let cli = std::fs::read_to_string(root().join("docs/cli.md")).unwrap();
    for needle in [
        "--restart",
        "--checkpoint-interval",
        "| 130 |",
        "--dump-system",
        "step,time,iterations,rel_residual,kinetic_energy,potential_energy,elastic_energy,dissipated_energy,max_speed,front_x,step_seconds",
        "spacing,n_fluid,unknowns,solver,iterations,rel_residual,setup_seconds,solve_seconds",
        "`out/validation`",
        "mph export-grid",
        "mph import",
        "mph bench",
        "mph solve-system",
        "mph plot-scaling",
    ] {
        assert!(cli.contains(needle), "docs/cli.md lacks `{needle}`");
    }
}

// `mph validate --quick` run from a fresh directory without --out writes out/validation/
// there (never docs/validation/), prints a PASS/FAIL verdict per row and overall, and marks
// the run as quick in the printed table, the table file, a marker file and the plot titles.
#[test]
fn quick_validate_writes_out_validation_with_verdicts_and_quick_marks() {
    let dir = common::temp_dir("first-hour", "validate");
    std::fs::create_dir_all(&dir).unwrap();
    // The fastest case family (about 10 s of CPU); the cases are compiled into the binary.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mph"))
        .args([
            "--threads",
            "1",
            "validate",
            "--quick",
            "--case",
            "hydrostatic",
        ])
        .current_dir(&dir)
        .output()
        .expect("the mph binary runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stdout}\n{stderr}");
    assert!(stdout.starts_with("**QUICK RUN"), "{stdout}");
    assert!(stdout.contains("| tolerance | verdict |"), "{stdout}");
    assert!(stdout.contains("| PASS |"), "{stdout}");
    assert!(!stdout.contains("| FAIL |"), "{stdout}");
    assert!(
        stdout.contains("PASS: all 8 checked rows are within their tolerance (quick run)"),
        "{stdout}"
    );
    let written = dir.join("out/validation");
    for f in [
        "hydrostatic.csv",
        "hydrostatic.png",
        "validation_table.md",
        "QUICK_RUN.txt",
    ] {
        assert!(written.join(f).is_file(), "missing out/validation/{f}");
    }
    assert!(!dir.join("docs").exists(), "wrote into docs/");
    let table = std::fs::read_to_string(written.join("validation_table.md")).unwrap();
    assert_eq!(table, stdout, "the table file is what was printed");
    // The plots' titles carry "[QUICK RUN]" too, but as pixels; the marker file is the text
    // a directory listing shows.
    let marker = std::fs::read_to_string(written.join("QUICK_RUN.txt")).unwrap();
    assert!(marker.contains("--quick"), "{marker}");
    let _ = std::fs::remove_dir_all(&dir);
}

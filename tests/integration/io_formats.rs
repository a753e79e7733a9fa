//! Round trips and failure modes of the output formats in `mph::io`: what ParaView and outside
//! solvers read must be exactly what the simulation had, and a failed write must never damage
//! a file that was already there.

use mph::io::atomic::write_atomic;
use mph::io::mtx::{read_mtx_coordinate, read_mtx_vector, write_mtx_coordinate, write_mtx_vector};
use mph::io::vtk::{read_vtu, write_pvd, write_vtu, PointData};
use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// A fresh directory per test, so tests running in parallel never see each other's files.
struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> Self {
        static N: AtomicUsize = AtomicUsize::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let dir = crate::common::temp_dir("io", &format!("{n}-{name}"));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }

    fn path(&self, file: &str) -> PathBuf {
        self.0.join(file)
    }

    fn files(&self) -> Vec<String> {
        let mut names: Vec<String> = fs::read_dir(&self.0)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = fs::remove_dir_all(&self.0);
    }
}

/// Deterministic xorshift, so failures reproduce.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }

    /// Values of every magnitude and sign, including subnormals, so that any loss of precision
    /// in printing or parsing shows up.
    fn wild_f64(&mut self) -> f64 {
        loop {
            let x = f64::from_bits(self.next());
            if x.is_finite() {
                return x;
            }
        }
    }

    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

fn same_bits(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

// ---------------------------------------------------------------------------------------------
// VTU / PVD

fn check_vtu_round_trip(n: usize) {
    let dir = TempDir::new("vtu");
    let path = dir.path("particles.vtu");
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15 ^ n as u64);
    let points: Vec<[f64; 3]> = (0..n)
        .map(|_| {
            [
                rng.unit(),
                rng.unit(),
                if n.is_multiple_of(2) { 0.0 } else { rng.unit() },
            ]
        })
        .collect();
    let pressure: Vec<f64> = (0..n).map(|_| rng.wild_f64()).collect();
    let velocity: Vec<[f64; 3]> = (0..n).map(|_| [rng.wild_f64(), rng.unit(), -0.0]).collect();
    let material: Vec<i32> = (0..n)
        .map(|i| [0, 1, -7, i32::MAX, i32::MIN][i % 5])
        .collect();

    write_vtu(
        &path,
        &points,
        &[
            ("velocity", PointData::Vector3(&velocity)),
            ("pressure", PointData::Scalar(&pressure)),
            ("material", PointData::Int(&material)),
        ],
    )
    .unwrap();
    let back = read_vtu(&path).unwrap();

    assert_eq!(back.points.len(), n);
    assert!(same_bits(back.points.as_flattened(), points.as_flattened()));
    let names: Vec<&str> = back.arrays.iter().map(|(s, _, _)| s.as_str()).collect();
    assert_eq!(names, ["velocity", "pressure", "material"]);
    let (v, c) = back.array("velocity").unwrap();
    assert_eq!(c, 3);
    assert!(same_bits(v, velocity.as_flattened()));
    let (p, c) = back.array("pressure").unwrap();
    assert_eq!(c, 1);
    assert!(same_bits(p, &pressure));
    let (m, c) = back.array("material").unwrap();
    assert_eq!(c, 1);
    let m: Vec<i32> = m.iter().map(|&x| x as i32).collect();
    assert_eq!(m, material);
    assert_eq!(
        dir.files(),
        ["particles.vtu"],
        "no temporary file may remain"
    );
}

#[test]
fn vtu_round_trip_empty() {
    check_vtu_round_trip(0);
}

#[test]
fn vtu_round_trip_one_point() {
    check_vtu_round_trip(1);
}

#[test]
fn vtu_round_trip_many_points() {
    check_vtu_round_trip(1000);
    check_vtu_round_trip(1001);
}

#[test]
fn vtu_without_point_data() {
    let dir = TempDir::new("vtu-bare");
    let path = dir.path("bare.vtu");
    let points = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]];
    write_vtu(&path, &points, &[]).unwrap();
    let back = read_vtu(&path).unwrap();
    assert_eq!(back.points, points);
    assert!(back.arrays.is_empty());
}

#[test]
fn vtu_name_needing_xml_escape_round_trips() {
    let dir = TempDir::new("vtu-escape");
    let path = dir.path("e.vtu");
    let s = [1.5];
    write_vtu(
        &path,
        &[[0.0; 3]],
        &[("a<b & \"c\"", PointData::Scalar(&s))],
    )
    .unwrap();
    let back = read_vtu(&path).unwrap();
    assert_eq!(back.arrays[0].0, "a<b & \"c\"");
}

#[test]
fn vtu_length_mismatch_is_an_error_and_writes_nothing() {
    let dir = TempDir::new("vtu-mismatch");
    let path = dir.path("bad.vtu");
    let points = [[0.0; 3]; 3];
    let short = [1.0, 2.0];
    let long_ids = [1, 2, 3, 4];
    let vec2 = [[0.0; 3]; 2];
    for data in [
        PointData::Scalar(&short),
        PointData::Int(&long_ids),
        PointData::Vector3(&vec2),
    ] {
        let err = write_vtu(&path, &points, &[("x", data)]).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
        assert!(err.to_string().contains("bad.vtu"), "{err}");
    }
    let ok = [1.0, 2.0, 3.0];
    let err = write_vtu(
        &path,
        &points,
        &[("x", PointData::Scalar(&ok)), ("x", PointData::Scalar(&ok))],
    )
    .unwrap_err();
    assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
    assert!(dir.files().is_empty());
}

/// Checks the file layout independently of `read_vtu`: the header, and that every `offset`
/// attribute points at a UInt64 size header whose block ends exactly where the next begins.
#[test]
fn vtu_header_and_appended_offsets_are_consistent() {
    let dir = TempDir::new("vtu-layout");
    let path = dir.path("layout.vtu");
    let n = 17;
    let points: Vec<[f64; 3]> = (0..n).map(|i| [i as f64, 0.5, 0.0]).collect();
    let s: Vec<f64> = (0..n).map(|i| i as f64 * 0.25).collect();
    let ids: Vec<i32> = (0..n as i32).collect();
    let v: Vec<[f64; 3]> = (0..n).map(|i| [i as f64; 3]).collect();
    write_vtu(
        &path,
        &points,
        &[
            ("s", PointData::Scalar(&s)),
            ("id", PointData::Int(&ids)),
            ("v", PointData::Vector3(&v)),
        ],
    )
    .unwrap();
    let bytes = fs::read(&path).unwrap();
    assert!(bytes.starts_with(b"<?xml"));
    let marker = b"<AppendedData encoding=\"raw\">";
    let start = bytes
        .windows(marker.len())
        .position(|w| w == marker)
        .unwrap();
    let header = std::str::from_utf8(&bytes[..start]).unwrap();
    assert!(header.contains("<VTKFile type=\"UnstructuredGrid\""));
    assert!(header.contains("header_type=\"UInt64\""));
    assert!(header.contains("byte_order=\"LittleEndian\""));
    assert!(header.contains(&format!("NumberOfPoints=\"{n}\" NumberOfCells=\"{n}\"")));
    let base = start
        + marker.len()
        + bytes[start + marker.len()..]
            .iter()
            .position(|&b| b == b'_')
            .unwrap()
        + 1;

    let offsets: Vec<usize> = header
        .split("offset=\"")
        .skip(1)
        .map(|rest| rest[..rest.find('"').unwrap()].parse().unwrap())
        .collect();
    // s, id, v, points, connectivity, offsets, types.
    let expected_sizes = [8 * n, 4 * n, 24 * n, 24 * n, 4 * n, 4 * n, n];
    assert_eq!(offsets.len(), expected_sizes.len());
    let mut at = 0;
    for (&offset, &size) in offsets.iter().zip(&expected_sizes) {
        assert_eq!(offset, at);
        let header = u64::from_le_bytes(bytes[base + at..base + at + 8].try_into().unwrap());
        assert_eq!(header as usize, size);
        at += 8 + size;
    }
    let tail = std::str::from_utf8(&bytes[base + at..]).unwrap();
    assert_eq!(tail.trim(), "</AppendedData>\n</VTKFile>");

    // The cells ParaView needs to draw points: vertex i is point i, types all VTK_VERTEX.
    let conn = base + offsets[4] + 8;
    let conn: Vec<i32> = bytes[conn..conn + 4 * n]
        .chunks_exact(4)
        .map(|c| i32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    assert_eq!(conn, (0..n as i32).collect::<Vec<_>>());
    let offs = base + offsets[5] + 8;
    let offs: Vec<i32> = bytes[offs..offs + 4 * n]
        .chunks_exact(4)
        .map(|c| i32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    assert_eq!(offs, (1..=n as i32).collect::<Vec<_>>());
    let types = base + offsets[6] + 8;
    assert!(bytes[types..types + n].iter().all(|&t| t == 1));
}

#[test]
fn vtu_reader_rejects_a_wrong_offset_or_truncation() {
    let dir = TempDir::new("vtu-corrupt");
    let path = dir.path("c.vtu");
    let s = [1.0, 2.0];
    write_vtu(&path, &[[0.0; 3]; 2], &[("s", PointData::Scalar(&s))]).unwrap();
    let good = fs::read(&path).unwrap();

    let text = String::from_utf8_lossy(&good).into_owned();
    // The second block (Points) starts at 8 + 16 = 24; pretend it starts 8 bytes later.
    assert!(text.contains("offset=\"24\""));
    let shifted = String::from_utf8_lossy(&good).replacen("offset=\"24\"", "offset=\"32\"", 1);
    // Replacing in the lossy text would damage binary bytes, so splice only the header.
    let header_end = text.find("<AppendedData").unwrap();
    let mut bad = shifted.as_bytes()[..header_end].to_vec();
    bad.extend_from_slice(&good[header_end..]);
    fs::write(&path, &bad).unwrap();
    assert_eq!(
        read_vtu(&path).unwrap_err().kind(),
        io::ErrorKind::InvalidData
    );

    fs::write(&path, &good[..good.len() - 35]).unwrap();
    assert_eq!(
        read_vtu(&path).unwrap_err().kind(),
        io::ErrorKind::InvalidData
    );
}

#[test]
fn pvd_lists_frames_in_order_with_exact_times() {
    let dir = TempDir::new("pvd");
    let path = dir.path("particles.pvd");
    let mut frames = Vec::new();
    for k in 0..5 {
        let t = k as f64 * 0.01 + 1e-17 * k as f64;
        frames.push((t, format!("frames/particles_{:06}.vtu", k * 10)));
        // Rewritten after every frame, as the run does.
        write_pvd(&path, &frames).unwrap();

        let text = fs::read_to_string(&path).unwrap();
        assert!(text.starts_with("<?xml"));
        assert!(text.contains("<VTKFile type=\"Collection\""));
        let listed: Vec<(f64, String)> = text
            .lines()
            .filter(|l| l.contains("<DataSet"))
            .map(|l| {
                let attr = |key: &str| {
                    let rest = &l[l.find(&format!("{key}=\"")).unwrap() + key.len() + 2..];
                    rest[..rest.find('"').unwrap()].to_owned()
                };
                assert_eq!(attr("part"), "0");
                (attr("timestep").parse().unwrap(), attr("file"))
            })
            .collect();
        assert_eq!(listed, frames);
    }
    assert_eq!(dir.files(), ["particles.pvd"]);
}

#[test]
fn pvd_rejects_non_finite_times() {
    let dir = TempDir::new("pvd-nan");
    let path = dir.path("p.pvd");
    let err = write_pvd(&path, &[(f64::NAN, "a.vtu".into())]).unwrap_err();
    assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
    assert!(dir.files().is_empty());
}

// ---------------------------------------------------------------------------------------------
// Atomic writes

#[test]
fn atomic_write_leaves_no_temporary_file() {
    let dir = TempDir::new("atomic");
    let path = dir.path("out.txt");
    write_atomic(&path, |w| w.write_all(b"first")).unwrap();
    write_atomic(&path, |w| w.write_all(b"second")).unwrap();
    assert_eq!(fs::read_to_string(&path).unwrap(), "second");
    assert_eq!(dir.files(), ["out.txt"]);
}

#[test]
fn failed_atomic_write_keeps_previous_content() {
    let dir = TempDir::new("atomic-fail");
    let path = dir.path("out.txt");
    write_atomic(&path, |w| w.write_all(b"good")).unwrap();
    let err = write_atomic(&path, |w| {
        // Much more than the buffer, so part of it has really reached the temporary file.
        w.write_all(&vec![b'x'; 3 << 20])?;
        Err(io::Error::other("simulated failure"))
    })
    .unwrap_err();
    assert_eq!(err.kind(), io::ErrorKind::Other);
    let msg = err.to_string();
    assert!(msg.contains("simulated failure"), "{msg}");
    assert!(msg.contains(&path.display().to_string()), "{msg}");
    assert_eq!(fs::read_to_string(&path).unwrap(), "good");
    assert_eq!(dir.files(), ["out.txt"]);

    // A failure before any file existed creates none.
    let fresh = dir.path("fresh.txt");
    write_atomic(&fresh, |_| Err(io::Error::other("no"))).unwrap_err();
    assert_eq!(dir.files(), ["out.txt"]);
}

#[test]
fn atomic_write_into_missing_directory_names_the_path() {
    let dir = TempDir::new("atomic-missing");
    let path = dir.path("no/such/dir/out.txt");
    let err = write_atomic(&path, |w| w.write_all(b"x")).unwrap_err();
    assert_eq!(err.kind(), io::ErrorKind::NotFound);
    assert!(err.to_string().contains("out.txt"), "{err}");
}

// ---------------------------------------------------------------------------------------------
// Matrix Market

#[test]
fn mtx_round_trip_is_exact() {
    let dir = TempDir::new("mtx");
    let path = dir.path("A.mtx");
    let mut rng = Rng(12345);
    let (nrows, ncols) = (300, 200);
    let mut entries: Vec<(usize, usize, f64)> = (0..5000)
        .map(|_| (rng.below(nrows), rng.below(ncols), rng.wild_f64()))
        .collect();
    entries.extend([
        (0, 0, -0.0),
        (1, 0, 5e-324),
        (2, 0, -f64::MIN_POSITIVE),
        (3, 0, f64::MAX),
        (4, 0, -1.0 / 3.0),
        (5, 0, 1e-300),
        (nrows - 1, ncols - 1, 0.1 + 0.2),
    ]);
    write_mtx_coordinate(&path, nrows, ncols, &entries, "test matrix\nsecond line").unwrap();

    let text = fs::read_to_string(&path).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "%%MatrixMarket matrix coordinate real general"
    );
    assert_eq!(lines.next().unwrap(), "% test matrix");
    assert_eq!(lines.next().unwrap(), "% second line");
    assert_eq!(
        lines.next().unwrap(),
        format!("{nrows} {ncols} {}", entries.len())
    );
    assert!(
        lines
            .next()
            .unwrap()
            .split(' ')
            .next()
            .unwrap()
            .parse::<usize>()
            .unwrap()
            >= 1
    );

    let (m, n, back) = read_mtx_coordinate(&path).unwrap();
    assert_eq!((m, n), (nrows, ncols));
    assert_eq!(back.len(), entries.len());
    for (a, b) in entries.iter().zip(&back) {
        assert_eq!((a.0, a.1, a.2.to_bits()), (b.0, b.1, b.2.to_bits()));
    }
    assert_eq!(dir.files(), ["A.mtx"]);
}

#[test]
fn mtx_empty_matrix_round_trips() {
    let dir = TempDir::new("mtx-empty");
    let path = dir.path("E.mtx");
    write_mtx_coordinate(&path, 4, 3, &[], "").unwrap();
    assert_eq!(read_mtx_coordinate(&path).unwrap(), (4, 3, vec![]));
}

#[test]
fn mtx_write_rejects_entries_outside_the_matrix() {
    let dir = TempDir::new("mtx-range");
    let path = dir.path("A.mtx");
    let err = write_mtx_coordinate(&path, 2, 2, &[(0, 0, 1.0), (2, 0, 1.0)], "").unwrap_err();
    assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
    assert!(dir.files().is_empty());
}

#[test]
fn mtx_vector_round_trip_lists_every_entry() {
    let dir = TempDir::new("mtx-vec");
    let path = dir.path("b.mtx");
    let mut rng = Rng(777);
    let mut v: Vec<f64> = (0..1000).map(|_| rng.wild_f64()).collect();
    v[3] = 0.0;
    v[4] = -0.0;
    v[999] = 0.0;
    write_mtx_vector(&path, &v, "right-hand side").unwrap();

    let (m, n, entries) = read_mtx_coordinate(&path).unwrap();
    assert_eq!((m, n, entries.len()), (1000, 1, 1000));
    assert!(entries
        .iter()
        .enumerate()
        .all(|(k, e)| e.0 == k && e.1 == 0));
    assert!(same_bits(&read_mtx_vector(&path).unwrap(), &v));

    write_mtx_vector(&path, &[], "").unwrap();
    assert!(read_mtx_vector(&path).unwrap().is_empty());
}

#[test]
fn mtx_symmetric_is_expanded_to_both_triangles() {
    let dir = TempDir::new("mtx-sym");
    let path = dir.path("S.mtx");
    fs::write(
        &path,
        "%%MatrixMarket matrix coordinate real symmetric\n\
         % a comment\n\
         %\n\
         3 3 4\n\
         1 1 4.0\n\
         2 1 -1\n\
         \n\
         3 2 -1.5e-3\n\
         3 3 2\n",
    )
    .unwrap();
    let (m, n, mut e) = read_mtx_coordinate(&path).unwrap();
    assert_eq!((m, n), (3, 3));
    e.sort_by_key(|a| (a.0, a.1));
    assert_eq!(
        e,
        [
            (0, 0, 4.0),
            (0, 1, -1.0),
            (1, 0, -1.0),
            (1, 2, -1.5e-3),
            (2, 1, -1.5e-3),
            (2, 2, 2.0)
        ]
    );

    fs::write(
        &path,
        "%%MatrixMarket matrix coordinate real skew-symmetric\n2 2 1\n2 1 3\n",
    )
    .unwrap();
    let (_, _, e) = read_mtx_coordinate(&path).unwrap();
    assert_eq!(e, [(1, 0, 3.0), (0, 1, -3.0)]);
}

#[test]
fn malformed_mtx_is_an_error_naming_the_line() {
    let dir = TempDir::new("mtx-bad");
    let path = dir.path("bad.mtx");
    let header = "%%MatrixMarket matrix coordinate real general\n";
    let cases: &[(&str, &str)] = &[
        ("", ":1:"),
        (
            "%%MatrixMarket matrix array real general\n2 1\n1\n2\n",
            ":1:",
        ),
        ("%%MatrixMarket matrix coordinate complex general\n", ":1:"),
        ("not a banner\n", ":1:"),
        (
            "%%MatrixMarket matrix coordinate real symmetric\n2 3 0\n",
            ":2:",
        ),
        (&format!("{header}% c\n2 2\n"), ":3:"),
        (&format!("{header}2 2 2\n1 1 1.0\n3 1 1.0\n"), ":4:"),
        (&format!("{header}2 2 2\n1 1 1.0\n0 1 1.0\n"), ":4:"),
        (&format!("{header}2 2 1\n1 1 one\n"), ":3:"),
        (&format!("{header}2 2 1\n1 1\n"), ":3:"),
        (&format!("{header}2 2 1\n1 1 1.0 7\n"), ":3:"),
        (&format!("{header}2 2 1\n1 1 1.0\n2 2 1.0\n"), ":4:"),
        (&format!("{header}2 2 3\n1 1 1.0\n2 2 1.0\n"), ":5:"),
    ];
    for (content, line) in cases {
        fs::write(&path, content).unwrap();
        let err = read_mtx_coordinate(&path).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidData, "{content:?}: {err}");
        let msg = err.to_string();
        assert!(
            msg.contains(&format!("bad.mtx{line}")),
            "{content:?}: {msg} should name line {line}"
        );
    }
    let err = read_mtx_coordinate(Path::new("/nonexistent/dir/x.mtx")).unwrap_err();
    assert_eq!(err.kind(), io::ErrorKind::NotFound);
    assert!(err.to_string().contains("x.mtx"));
}

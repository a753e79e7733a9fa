//! Matrix Market (`.mtx`) files, so that dumped linear systems can be checked and solved by
//! outside tools (PETSc, PyAMG, SciPy, …).
//!
//! Values are printed in Rust's shortest round-trip form (`{:e}`), so reading a file back gives
//! bit-identical `f64`s: a solver run on the dumped system sees exactly the system `mph` solved.
//! Vectors are written in coordinate format too (one column, every entry listed, zeros
//! included), as the output contract asks, so one reader handles all dumped files.

use super::atomic::{with_path, write_atomic};
use std::fs::File;
use std::io::{self, BufRead, BufReader, Write};
use std::path::Path;

/// Writes an `nrows × ncols` sparse matrix given as 0-based `(row, column, value)` entries, in
/// the given order (atomically).
///
/// `comment` goes into `%` lines after the banner (one per line of `comment`). An entry outside
/// the matrix is an `InvalidInput` error and nothing is written. Duplicate entries are written
/// as given; most readers sum them.
pub fn write_mtx_coordinate(
    path: &Path,
    nrows: usize,
    ncols: usize,
    entries: &[(usize, usize, f64)],
    comment: &str,
) -> io::Result<()> {
    if let Some(k) = entries
        .iter()
        .position(|&(i, j, _)| i >= nrows || j >= ncols)
    {
        let (i, j, _) = entries[k];
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!(
                "{}: entry {k} at (row {i}, column {j}) lies outside the {nrows}x{ncols} matrix",
                path.display()
            ),
        ));
    }
    write_atomic(path, |w| {
        write_banner(w, comment)?;
        writeln!(w, "{nrows} {ncols} {}", entries.len())?;
        for &(i, j, v) in entries {
            writeln!(w, "{} {} {v:e}", i + 1, j + 1)?;
        }
        Ok(())
    })
}

/// Writes `v` as an `n × 1` coordinate matrix listing every entry (atomically).
pub fn write_mtx_vector(path: &Path, v: &[f64], comment: &str) -> io::Result<()> {
    write_atomic(path, |w| {
        write_banner(w, comment)?;
        writeln!(w, "{} 1 {}", v.len(), v.len())?;
        for (i, x) in v.iter().enumerate() {
            writeln!(w, "{} 1 {x:e}", i + 1)?;
        }
        Ok(())
    })
}

fn write_banner(w: &mut impl Write, comment: &str) -> io::Result<()> {
    w.write_all(b"%%MatrixMarket matrix coordinate real general\n")?;
    if comment.is_empty() {
        w.write_all(b"%\n")?;
    }
    for line in comment.lines() {
        writeln!(w, "% {line}")?;
    }
    Ok(())
}

/// 0-based `(row, column, value)` entries of a sparse matrix.
pub type Triplets = Vec<(usize, usize, f64)>;

#[derive(Clone, Copy, PartialEq)]
enum Symmetry {
    General,
    Symmetric,
    SkewSymmetric,
}

/// Reads a coordinate Matrix Market file: `(nrows, ncols, entries)` with 0-based indices, in
/// file order.
///
/// Fields `real`, `double`, `integer` and `pattern` (value 1) are accepted, with symmetry
/// `general`, `symmetric` or `skew-symmetric`; for the latter two every off-diagonal entry is
/// also returned mirrored (negated for skew), right after the stored one, so callers always get
/// the full matrix. Malformed content is an `InvalidData` error naming the file and line.
pub fn read_mtx_coordinate(path: &Path) -> io::Result<(usize, usize, Triplets)> {
    let file = File::open(path).map_err(|e| with_path(path, e))?;
    let mut r = BufReader::with_capacity(1 << 20, file);
    let mut line = String::new();
    let mut lineno = 0usize;
    let bad = |lineno: usize, msg: &str| {
        io::Error::new(
            io::ErrorKind::InvalidData,
            format!("{}:{lineno}: {msg}", path.display()),
        )
    };
    // Reads the next line into `line`; false at end of file.
    let mut next = |line: &mut String, lineno: &mut usize| -> io::Result<bool> {
        line.clear();
        let n = r.read_line(line).map_err(|e| with_path(path, e))?;
        *lineno += 1;
        Ok(n > 0)
    };

    if !next(&mut line, &mut lineno)? {
        return Err(bad(lineno, "empty file"));
    }
    let banner: Vec<String> = line
        .split_ascii_whitespace()
        .map(str::to_ascii_lowercase)
        .collect();
    let banner: Vec<&str> = banner.iter().map(String::as_str).collect();
    let (pattern, symmetry) = match banner.as_slice() {
        ["%%matrixmarket", "matrix", "coordinate", field, symmetry] => {
            let pattern = match *field {
                "real" | "double" | "integer" => false,
                "pattern" => true,
                _ => return Err(bad(lineno, &format!("unsupported field {field:?}"))),
            };
            let symmetry = match *symmetry {
                "general" => Symmetry::General,
                "symmetric" => Symmetry::Symmetric,
                "skew-symmetric" => Symmetry::SkewSymmetric,
                _ => return Err(bad(lineno, &format!("unsupported symmetry {symmetry:?}"))),
            };
            (pattern, symmetry)
        }
        _ => {
            return Err(bad(
                lineno,
                "expected banner '%%MatrixMarket matrix coordinate <field> <symmetry>'",
            ))
        }
    };

    // Size line, after any comments and blank lines.
    let (nrows, ncols, nnz) = loop {
        if !next(&mut line, &mut lineno)? {
            return Err(bad(lineno, "missing size line 'rows columns entries'"));
        }
        let t = line.trim();
        if t.is_empty() || t.starts_with('%') {
            continue;
        }
        let mut it = t.split_ascii_whitespace().map(str::parse::<usize>);
        match (it.next(), it.next(), it.next(), it.next()) {
            (Some(Ok(m)), Some(Ok(n)), Some(Ok(nnz)), None) => break (m, n, nnz),
            _ => return Err(bad(lineno, "expected size line 'rows columns entries'")),
        }
    };
    if symmetry != Symmetry::General && nrows != ncols {
        return Err(bad(lineno, "a symmetric matrix must be square"));
    }

    // Capped so that a corrupt entry count cannot make us allocate absurd amounts up front.
    let mirrored = if symmetry == Symmetry::General { 1 } else { 2 };
    let mut entries = Vec::with_capacity(nnz.saturating_mul(mirrored).min(1 << 26));
    let mut read = 0usize;
    while next(&mut line, &mut lineno)? {
        let t = line.trim();
        if t.is_empty() || t.starts_with('%') {
            continue;
        }
        if read == nnz {
            return Err(bad(
                lineno,
                &format!("more entries than the {nnz} the size line announces"),
            ));
        }
        let mut it = t.split_ascii_whitespace();
        let index = |s: Option<&str>, n: usize| {
            s.and_then(|s| s.parse::<usize>().ok())
                .filter(|&k| (1..=n).contains(&k))
                .map(|k| k - 1)
        };
        let i = index(it.next(), nrows)
            .ok_or_else(|| bad(lineno, &format!("expected a row index in 1..={nrows}")))?;
        let j = index(it.next(), ncols)
            .ok_or_else(|| bad(lineno, &format!("expected a column index in 1..={ncols}")))?;
        let v = if pattern {
            1.0
        } else {
            it.next()
                .and_then(|s| s.parse::<f64>().ok())
                .ok_or_else(|| bad(lineno, "expected a value"))?
        };
        if it.next().is_some() {
            return Err(bad(lineno, "trailing text after the entry"));
        }
        entries.push((i, j, v));
        match symmetry {
            Symmetry::General => {}
            Symmetry::Symmetric if i != j => entries.push((j, i, v)),
            Symmetry::SkewSymmetric if i != j => entries.push((j, i, -v)),
            Symmetry::Symmetric => {}
            Symmetry::SkewSymmetric => {
                return Err(bad(
                    lineno,
                    "a skew-symmetric matrix has no diagonal entries",
                ))
            }
        }
        read += 1;
    }
    if read != nnz {
        return Err(bad(
            lineno,
            &format!("file ends after {read} of the {nnz} announced entries"),
        ));
    }
    Ok((nrows, ncols, entries))
}

/// Reads a vector written by [`write_mtx_vector`] (any `n × 1` coordinate file): entries not
/// listed are zero and duplicates are summed, as for a sparse matrix.
pub fn read_mtx_vector(path: &Path) -> io::Result<Vec<f64>> {
    let (nrows, ncols, entries) = read_mtx_coordinate(path)?;
    if ncols != 1 {
        return Err(io::Error::new(
            io::ErrorKind::InvalidData,
            format!(
                "{}: expected a vector (one column), found {ncols} columns",
                path.display()
            ),
        ));
    }
    let mut v = vec![0.0; nrows];
    // Assigning the first value (rather than adding it to 0.0) keeps the sign of -0.0.
    let mut seen = vec![false; nrows];
    for (i, _, x) in entries {
        v[i] = if seen[i] { v[i] + x } else { x };
        seen[i] = true;
    }
    Ok(v)
}

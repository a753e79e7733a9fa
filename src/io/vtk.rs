//! ParaView output: one VTK XML UnstructuredGrid (`.vtu`) per frame and a `.pvd` collection
//! that makes the frames a time series.
//!
//! Frames use raw appended binary data (`header_type="UInt64"`, little endian): base64 or ASCII
//! would be several times larger and slower for millions of particles, and 64-bit block headers
//! keep arrays above 4 GiB legal. Each particle is one `VTK_VERTEX` cell, because ParaView does
//! not render points that belong to no cell.

use super::atomic::{with_path, write_atomic};
use std::fmt::Write as _;
use std::fs;
use std::io::{self, Write};
use std::path::Path;

/// VTK cell type id of a single point.
const VTK_VERTEX: u8 = 1;

/// One per-point array of a frame.
#[derive(Debug, Clone, Copy)]
pub enum PointData<'a> {
    /// Written as `Float64`, 1 component.
    Scalar(&'a [f64]),
    /// Written as `Float64`, 3 components.
    Vector3(&'a [[f64; 3]]),
    /// Written as `Int32`, 1 component (material and type ids).
    Int(&'a [i32]),
}

impl PointData<'_> {
    fn len(&self) -> usize {
        match self {
            PointData::Scalar(v) => v.len(),
            PointData::Vector3(v) => v.len(),
            PointData::Int(v) => v.len(),
        }
    }

    fn vtk_type(&self) -> &'static str {
        match self {
            PointData::Scalar(_) | PointData::Vector3(_) => "Float64",
            PointData::Int(_) => "Int32",
        }
    }

    fn components(&self) -> usize {
        match self {
            PointData::Vector3(_) => 3,
            PointData::Scalar(_) | PointData::Int(_) => 1,
        }
    }

    fn byte_len(&self) -> u64 {
        let elem = match self {
            PointData::Scalar(_) | PointData::Vector3(_) => 8,
            PointData::Int(_) => 4,
        };
        (self.len() * self.components() * elem) as u64
    }
}

/// Width of the cell connectivity and offsets arrays: 32 bits halve their size, 64 bits are
/// needed only beyond `i32::MAX` points.
#[derive(Clone, Copy)]
enum IndexWidth {
    I32,
    I64,
}

impl IndexWidth {
    fn for_points(n: usize) -> Self {
        if n < i32::MAX as usize {
            IndexWidth::I32
        } else {
            IndexWidth::I64
        }
    }

    fn name(self) -> &'static str {
        match self {
            IndexWidth::I32 => "Int32",
            IndexWidth::I64 => "Int64",
        }
    }

    fn bytes(self) -> u64 {
        match self {
            IndexWidth::I32 => 4,
            IndexWidth::I64 => 8,
        }
    }

    fn write(self, w: &mut impl Write, v: usize) -> io::Result<()> {
        match self {
            // `for_points` guarantees that every index fits.
            IndexWidth::I32 => w.write_all(&(v as i32).to_le_bytes()),
            IndexWidth::I64 => w.write_all(&(v as i64).to_le_bytes()),
        }
    }
}

fn invalid_input(msg: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidInput, msg)
}

/// Writes a point cloud with per-point arrays to `path` (atomically).
///
/// Every array must have `points.len()` entries and names must be distinct and non-empty;
/// otherwise nothing is written and an `InvalidInput` error is returned.
pub fn write_vtu(path: &Path, points: &[[f64; 3]], data: &[(&str, PointData)]) -> io::Result<()> {
    let n = points.len();
    for (i, (name, array)) in data.iter().enumerate() {
        if name.is_empty() {
            return Err(invalid_input(format!(
                "{}: point array {i} has an empty name",
                path.display()
            )));
        }
        if data[..i].iter().any(|(other, _)| other == name) {
            return Err(invalid_input(format!(
                "{}: point array name {name:?} is used twice",
                path.display()
            )));
        }
        if array.len() != n {
            return Err(invalid_input(format!(
                "{}: point array {name:?} has {} entries but there are {n} points",
                path.display(),
                array.len()
            )));
        }
    }

    let index = IndexWidth::for_points(n);
    let header = vtu_header(points, data, index);
    write_atomic(path, |w| {
        w.write_all(header.as_bytes())?;
        for (_, array) in data {
            w.write_all(&array.byte_len().to_le_bytes())?;
            match array {
                PointData::Scalar(v) => write_f64s(w, v)?,
                PointData::Vector3(v) => write_f64s(w, v.as_flattened())?,
                PointData::Int(v) => {
                    for x in *v {
                        w.write_all(&x.to_le_bytes())?;
                    }
                }
            }
        }
        w.write_all(&((n * 24) as u64).to_le_bytes())?;
        write_f64s(w, points.as_flattened())?;
        w.write_all(&(n as u64 * index.bytes()).to_le_bytes())?;
        for i in 0..n {
            index.write(w, i)?;
        }
        w.write_all(&(n as u64 * index.bytes()).to_le_bytes())?;
        for i in 1..=n {
            index.write(w, i)?;
        }
        w.write_all(&(n as u64).to_le_bytes())?;
        w.write_all(&vec![VTK_VERTEX; n])?;
        w.write_all(b"\n  </AppendedData>\n</VTKFile>\n")
    })
}

fn write_f64s(w: &mut impl Write, v: &[f64]) -> io::Result<()> {
    // Converting in chunks lets the compiler turn the loop into plain copies on little-endian
    // machines instead of one buffered write call per value.
    let mut buf = [0u8; 8 * 1024];
    for chunk in v.chunks(1024) {
        for (dst, x) in buf.chunks_exact_mut(8).zip(chunk) {
            dst.copy_from_slice(&x.to_le_bytes());
        }
        w.write_all(&buf[..8 * chunk.len()])?;
    }
    Ok(())
}

/// The XML part up to and including the `_` that starts the appended data. Offsets follow the
/// write order in `write_vtu`: point data, points, connectivity, offsets, types.
fn vtu_header(points: &[[f64; 3]], data: &[(&str, PointData)], index: IndexWidth) -> String {
    let n = points.len();
    let mut s = String::with_capacity(1024 + 128 * data.len());
    let mut offset = 0u64;
    let mut next = |bytes: u64| {
        let at = offset;
        offset += 8 + bytes;
        at
    };
    // `fmt::Write` for `String` cannot fail, so the results are ignored.
    let _ = write!(
        s,
        "<?xml version=\"1.0\"?>\n\
         <VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" \
         header_type=\"UInt64\">\n  <UnstructuredGrid>\n    \
         <Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{n}\">\n      <PointData>\n"
    );
    for (name, array) in data {
        let _ = writeln!(
            s,
            "        <DataArray type=\"{}\" Name=\"{}\" NumberOfComponents=\"{}\" \
             format=\"appended\" offset=\"{}\"/>",
            array.vtk_type(),
            xml_escape(name),
            array.components(),
            next(array.byte_len())
        );
    }
    let _ = write!(
        s,
        "      </PointData>\n      <Points>\n        \
         <DataArray type=\"Float64\" Name=\"Points\" NumberOfComponents=\"3\" \
         format=\"appended\" offset=\"{}\"/>\n      </Points>\n      <Cells>\n",
        next(24 * n as u64)
    );
    let index_bytes = index.bytes() * n as u64;
    let _ = writeln!(
        s,
        "        <DataArray type=\"{}\" Name=\"connectivity\" format=\"appended\" offset=\"{}\"/>",
        index.name(),
        next(index_bytes)
    );
    let _ = writeln!(
        s,
        "        <DataArray type=\"{}\" Name=\"offsets\" format=\"appended\" offset=\"{}\"/>",
        index.name(),
        next(index_bytes)
    );
    let _ = write!(
        s,
        "        <DataArray type=\"UInt8\" Name=\"types\" format=\"appended\" offset=\"{}\"/>\n      \
         </Cells>\n    </Piece>\n  </UnstructuredGrid>\n  \
         <AppendedData encoding=\"raw\">\n   _",
        next(n as u64)
    );
    s
}

/// Writes a ParaView collection listing `frames` as `(time, file)` pairs, in the given order
/// (atomically).
///
/// File names are written as given, so they should be relative to the directory of `path`.
/// Times are printed in Rust's shortest round-trip form, so no precision is lost; a non-finite
/// time is an `InvalidInput` error.
pub fn write_pvd(path: &Path, frames: &[(f64, String)]) -> io::Result<()> {
    if let Some((t, file)) = frames.iter().find(|(t, _)| !t.is_finite()) {
        return Err(invalid_input(format!(
            "{}: frame {file:?} has non-finite time {t}",
            path.display()
        )));
    }
    let mut s = String::with_capacity(128 + 96 * frames.len());
    s.push_str(
        "<?xml version=\"1.0\"?>\n\
         <VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n  \
         <Collection>\n",
    );
    for (t, file) in frames {
        let _ = writeln!(
            s,
            "    <DataSet timestep=\"{t:e}\" group=\"\" part=\"0\" file=\"{}\"/>",
            xml_escape(file)
        );
    }
    s.push_str("  </Collection>\n</VTKFile>\n");
    write_atomic(path, |w| w.write_all(s.as_bytes()))
}

/// Writes the `.pvtu` of a frame split into pieces (atomically): the arrays every piece
/// holds, declared by name, type and components from `data` (their values are not read, so
/// a rank holding no particle can declare what the others write), and the pieces' files,
/// relative to the directory of `path`, in the given order.
///
/// The same checks on the names as [`write_vtu`]; no piece is an `InvalidInput` error.
pub fn write_pvtu(path: &Path, data: &[(&str, PointData)], pieces: &[String]) -> io::Result<()> {
    for (i, (name, _)) in data.iter().enumerate() {
        if name.is_empty() || data[..i].iter().any(|(other, _)| other == name) {
            return Err(invalid_input(format!(
                "{}: point array {i} ({name:?}) has an empty or repeated name",
                path.display()
            )));
        }
    }
    if pieces.is_empty() {
        return Err(invalid_input(format!("{}: no piece", path.display())));
    }
    let mut s = String::with_capacity(512 + 128 * data.len() + 64 * pieces.len());
    s.push_str(
        "<?xml version=\"1.0\"?>\n\
         <VTKFile type=\"PUnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" \
         header_type=\"UInt64\">\n  <PUnstructuredGrid GhostLevel=\"0\">\n    <PPointData>\n",
    );
    for (name, array) in data {
        let _ = writeln!(
            s,
            "      <PDataArray type=\"{}\" Name=\"{}\" NumberOfComponents=\"{}\"/>",
            array.vtk_type(),
            xml_escape(name),
            array.components()
        );
    }
    s.push_str(
        "    </PPointData>\n    <PPoints>\n      \
         <PDataArray type=\"Float64\" Name=\"Points\" NumberOfComponents=\"3\"/>\n    \
         </PPoints>\n",
    );
    for piece in pieces {
        let _ = writeln!(s, "    <Piece Source=\"{}\"/>", xml_escape(piece));
    }
    s.push_str("  </PUnstructuredGrid>\n</VTKFile>\n");
    write_atomic(path, |w| w.write_all(s.as_bytes()))
}

/// What [`read_pvtu`] found: the declared point arrays (name, VTK type, components) and the
/// pieces' files as written (relative to the `.pvtu`'s directory).
#[derive(Debug, Clone, PartialEq)]
pub struct PvtuData {
    pub arrays: Vec<(String, String, usize)>,
    pub pieces: Vec<String>,
}

/// Reads back a file written by [`write_pvtu`] (for tests and tools): checks that it is a
/// `PUnstructuredGrid` with 3-component `Float64` points, and that every element it opens
/// is closed.
pub fn read_pvtu(path: &Path) -> io::Result<PvtuData> {
    let text = fs::read_to_string(path).map_err(|e| with_path(path, e))?;
    let bad = |msg: &str| invalid_data(path, msg);
    let mut arrays = Vec::new();
    let mut pieces = Vec::new();
    let mut points = false;
    let mut section = "";
    for (tag, attrs) in xml_tags(path, &text)? {
        let attr = |key: &str| attribute(attrs, key);
        match tag {
            "VTKFile" if attr("type").as_deref() != Some("PUnstructuredGrid") => {
                return Err(bad("not a PUnstructuredGrid"))
            }
            "PPointData" | "PPoints" => section = tag,
            "/PPointData" | "/PPoints" => section = "",
            "PDataArray" => {
                let components = match attr("NumberOfComponents") {
                    None => 1,
                    some => parse_attr::<usize>(path, &some, "NumberOfComponents")?,
                };
                let vtk_type = attr("type").unwrap_or_default();
                match section {
                    "PPointData" => arrays.push((
                        attr("Name").map(|s| xml_unescape(&s)).unwrap_or_default(),
                        vtk_type,
                        components,
                    )),
                    "PPoints" if vtk_type == "Float64" && components == 3 => points = true,
                    _ => return Err(bad("unexpected PDataArray")),
                }
            }
            "Piece" => pieces.push(
                attr("Source")
                    .map(|s| xml_unescape(&s))
                    .ok_or_else(|| bad("Piece without Source"))?,
            ),
            _ => {}
        }
    }
    if !points {
        return Err(bad("no 3-component Float64 PPoints"));
    }
    Ok(PvtuData { arrays, pieces })
}

/// A frame as one dataset: a `.vtu`, or a `.pvtu` with its pieces (paths relative to it)
/// read in order and concatenated, points and every point array.
pub fn read_frame(path: &Path) -> io::Result<VtuData> {
    if path.extension().and_then(|e| e.to_str()) != Some("pvtu") {
        return read_vtu(path);
    }
    let index = read_pvtu(path)?;
    let base = path.parent().unwrap_or_else(|| Path::new("."));
    let mut all = VtuData {
        points: Vec::new(),
        arrays: Vec::new(),
    };
    for (k, piece) in index.pieces.iter().enumerate() {
        let piece_path = base.join(piece);
        let data = read_vtu(&piece_path)?;
        if k == 0 {
            all.arrays = data
                .arrays
                .iter()
                .map(|(n, _, c)| (n.clone(), Vec::new(), *c))
                .collect();
        }
        let names = |a: &[(String, Vec<f64>, usize)]| -> Vec<(String, usize)> {
            a.iter().map(|(n, _, c)| (n.clone(), *c)).collect()
        };
        if names(&data.arrays) != names(&all.arrays) {
            return Err(invalid_data(
                &piece_path,
                "its point arrays are not those of the first piece",
            ));
        }
        all.points.extend_from_slice(&data.points);
        for (into, (_, v, _)) in all.arrays.iter_mut().zip(data.arrays) {
            into.1.extend(v);
        }
    }
    Ok(all)
}

/// Reads back a collection written by [`write_pvd`]: its `(time, file)` entries in order.
pub fn read_pvd(path: &Path) -> io::Result<Vec<(f64, String)>> {
    let text = fs::read_to_string(path).map_err(|e| with_path(path, e))?;
    let mut frames = Vec::new();
    let mut collection = false;
    for (tag, attrs) in xml_tags(path, &text)? {
        match tag {
            "VTKFile" => collection = attribute(attrs, "type").as_deref() == Some("Collection"),
            "DataSet" => {
                let t = parse_attr::<f64>(path, &attribute(attrs, "timestep"), "timestep")?;
                let file = attribute(attrs, "file")
                    .map(|s| xml_unescape(&s))
                    .ok_or_else(|| invalid_data(path, "DataSet without file"))?;
                frames.push((t, file));
            }
            _ => {}
        }
    }
    if !collection {
        return Err(invalid_data(path, "not a VTK Collection"));
    }
    Ok(frames)
}

/// The elements of a small XML file as (name, attributes), closing tags as `/name`;
/// self-closing tags count as opened and closed. Checks that the file is XML, that every
/// element is closed in order and that there is one root.
fn xml_tags<'a>(path: &Path, text: &'a str) -> io::Result<Vec<(&'a str, &'a str)>> {
    let bad = |msg: String| invalid_data(path, msg);
    if !text.trim_start().starts_with("<?xml") {
        return Err(bad("not an XML file".into()));
    }
    let mut tags = Vec::new();
    let mut open: Vec<&str> = Vec::new();
    let mut roots = 0;
    let mut rest = text;
    while let Some(lt) = rest.find('<') {
        let gt = rest[lt..]
            .find('>')
            .ok_or_else(|| bad("unterminated XML tag".into()))?;
        let tag = &rest[lt + 1..lt + gt];
        rest = &rest[lt + gt + 1..];
        if tag.starts_with('?') {
            continue;
        }
        let closes_itself = tag.ends_with('/');
        let tag = tag.trim_end_matches('/');
        let (name, attrs) = tag.split_once(char::is_whitespace).unwrap_or((tag, ""));
        if let Some(closed) = name.strip_prefix('/') {
            if open.pop() != Some(closed) {
                return Err(bad(format!("</{closed}> closes no open <{closed}>")));
            }
        } else {
            if open.is_empty() {
                roots += 1;
            }
            if !closes_itself {
                open.push(name);
            }
        }
        tags.push((name, attrs));
    }
    if let Some(unclosed) = open.last() {
        return Err(bad(format!("<{unclosed}> is not closed")));
    }
    if roots != 1 {
        return Err(bad(format!("{roots} root elements")));
    }
    Ok(tags)
}

fn xml_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

fn xml_unescape(s: &str) -> String {
    s.replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&quot;", "\"")
        .replace("&apos;", "'")
        .replace("&amp;", "&")
}

/// What [`read_vtu`] found in a file.
#[derive(Debug, Clone, PartialEq)]
pub struct VtuData {
    pub points: Vec<[f64; 3]>,
    /// Point arrays in file order: name, values (point-major, integers converted exactly) and
    /// number of components.
    pub arrays: Vec<(String, Vec<f64>, usize)>,
}

impl VtuData {
    /// The values and number of components of the point array called `name`.
    pub fn array(&self, name: &str) -> Option<(&[f64], usize)> {
        self.arrays
            .iter()
            .find(|(n, _, _)| n == name)
            .map(|(_, v, c)| (v.as_slice(), *c))
    }
}

struct ArrayTag {
    section: Section,
    name: String,
    vtk_type: String,
    components: usize,
    offset: u64,
}

#[derive(Clone, Copy, PartialEq, Debug)]
enum Section {
    None,
    PointData,
    Points,
    Cells,
}

fn invalid_data(path: &Path, msg: impl std::fmt::Display) -> io::Error {
    io::Error::new(
        io::ErrorKind::InvalidData,
        format!("{}: {msg}", path.display()),
    )
}

/// Reads back a file written by [`write_vtu`].
///
/// Only that layout is understood (raw appended data, UInt64 headers, little endian, one vertex
/// cell per point); this is for tests and tools, not a general VTK reader. It checks block
/// sizes, that the blocks tile the appended section exactly and that the cells are the vertex
/// cells `write_vtu` writes, so a wrong offset anywhere is reported rather than misread.
pub fn read_vtu(path: &Path) -> io::Result<VtuData> {
    let bytes = fs::read(path).map_err(|e| with_path(path, e))?;
    let bad = |msg: &str| invalid_data(path, msg);

    const START: &[u8] = b"<AppendedData encoding=\"raw\">";
    let start = find(&bytes, START).ok_or_else(|| bad("no raw <AppendedData> section"))?;
    let underscore = bytes[start + START.len()..]
        .iter()
        .position(|&b| b == b'_')
        .map(|p| start + START.len() + p)
        .ok_or_else(|| bad("no '_' starting the appended data"))?;
    let header =
        std::str::from_utf8(&bytes[..start]).map_err(|_| bad("XML header is not UTF-8"))?;
    let base = underscore + 1;

    if !header.trim_start().starts_with("<?xml") {
        return Err(bad("not an XML file"));
    }
    let mut is_vtk_file = false;
    let mut n_points = None;
    let mut section = Section::None;
    let mut tags = Vec::new();
    let mut rest = header;
    while let Some(lt) = rest.find('<') {
        let gt = rest[lt..]
            .find('>')
            .ok_or_else(|| bad("unterminated XML tag"))?;
        let tag = &rest[lt + 1..lt + gt];
        rest = &rest[lt + gt + 1..];
        let tag = tag.trim_end_matches('/');
        let (tag_name, attrs) = tag.split_once(char::is_whitespace).unwrap_or((tag, ""));
        let attr = |key: &str| attribute(attrs, key);
        match tag_name {
            "VTKFile"
                if attr("type").as_deref() != Some("UnstructuredGrid")
                    || attr("byte_order").as_deref() != Some("LittleEndian")
                    || attr("header_type").as_deref() != Some("UInt64") =>
            {
                return Err(bad(
                    "expected a little-endian UnstructuredGrid with UInt64 headers",
                ));
            }
            "VTKFile" => is_vtk_file = true,
            "Piece" => {
                if n_points.is_some() {
                    return Err(bad("more than one Piece"));
                }
                let n = parse_attr::<usize>(path, &attr("NumberOfPoints"), "NumberOfPoints")?;
                let cells = parse_attr::<usize>(path, &attr("NumberOfCells"), "NumberOfCells")?;
                if cells != n {
                    return Err(bad("NumberOfCells differs from NumberOfPoints"));
                }
                n_points = Some(n);
            }
            "PointData" => section = Section::PointData,
            "Points" => section = Section::Points,
            "Cells" => section = Section::Cells,
            "/PointData" | "/Points" | "/Cells" => section = Section::None,
            "DataArray" => {
                if attr("format").as_deref() != Some("appended") {
                    return Err(bad("DataArray is not in appended format"));
                }
                let components = match attr("NumberOfComponents") {
                    None => 1,
                    some => parse_attr::<usize>(path, &some, "NumberOfComponents")?,
                };
                tags.push(ArrayTag {
                    section,
                    name: attr("Name").map(|s| xml_unescape(&s)).unwrap_or_default(),
                    vtk_type: attr("type").unwrap_or_default(),
                    components,
                    offset: parse_attr::<u64>(path, &attr("offset"), "offset")?,
                });
            }
            _ => {}
        }
    }
    if !is_vtk_file {
        return Err(bad("no <VTKFile> element"));
    }
    let n = n_points.ok_or_else(|| bad("no Piece"))?;

    // Blocks must follow each other without gaps or overlaps, and the closing tag must follow
    // the last one: this is what catches a wrong offset.
    let mut order: Vec<usize> = (0..tags.len()).collect();
    order.sort_by_key(|&i| tags[i].offset);
    let mut expected = 0u64;
    let mut blocks = vec![&bytes[..0]; tags.len()];
    for &i in &order {
        let tag = &tags[i];
        if tag.offset != expected {
            return Err(invalid_data(
                path,
                format!(
                    "array {:?} starts at offset {} but the previous block ends at {expected}",
                    tag.name, tag.offset
                ),
            ));
        }
        let (data, next) = block(&bytes, base, tag.offset).ok_or_else(|| {
            invalid_data(
                path,
                format!("array {:?}: block runs past end of file", tag.name),
            )
        })?;
        expected = next;
        blocks[i] = data;
    }
    let tail = bytes
        .get(base + expected as usize..)
        .and_then(|t| std::str::from_utf8(t).ok())
        .filter(|t| t.trim_start().starts_with("</AppendedData>"));
    if tail.is_none() {
        return Err(bad("the last block is not followed by </AppendedData>"));
    }

    let mut points = None;
    let mut arrays = Vec::new();
    let mut connectivity = None;
    let mut offsets = None;
    let mut types = None;
    for (tag, data) in tags.iter().zip(blocks) {
        let values = decode(&tag.vtk_type, data).ok_or_else(|| {
            invalid_data(
                path,
                format!(
                    "array {:?}: {} bytes do not hold whole {} values",
                    tag.name,
                    data.len(),
                    tag.vtk_type
                ),
            )
        })?;
        if values.len() != n * tag.components {
            return Err(invalid_data(
                path,
                format!(
                    "array {:?} has {} values, expected {n} points x {} components",
                    tag.name,
                    values.len(),
                    tag.components
                ),
            ));
        }
        match (tag.section, tag.name.as_str()) {
            (Section::PointData, name) => arrays.push((name.to_owned(), values, tag.components)),
            (Section::Points, _) if tag.components == 3 => points = Some(values),
            (Section::Cells, "connectivity") => connectivity = Some(values),
            (Section::Cells, "offsets") => offsets = Some(values),
            (Section::Cells, "types") => types = Some(values),
            _ => {
                return Err(invalid_data(
                    path,
                    format!("unexpected array {:?} in {:?}", tag.name, tag.section),
                ))
            }
        }
    }
    let points = points.ok_or_else(|| bad("no 3-component Points array"))?;
    let (Some(connectivity), Some(offsets), Some(types)) = (connectivity, offsets, types) else {
        return Err(bad("Cells lack connectivity, offsets or types"));
    };
    let is_vertex_cloud = connectivity.iter().enumerate().all(|(i, &c)| c == i as f64)
        && offsets
            .iter()
            .enumerate()
            .all(|(i, &o)| o == (i + 1) as f64)
        && types.iter().all(|&t| t == f64::from(VTK_VERTEX));
    if !is_vertex_cloud {
        return Err(bad("cells are not one vertex per point"));
    }
    Ok(VtuData {
        points: points.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        arrays,
    })
}

/// The data of the block at `offset` (after the 8-byte size header) and the offset just past it.
fn block(bytes: &[u8], base: usize, offset: u64) -> Option<(&[u8], u64)> {
    let at = base.checked_add(usize::try_from(offset).ok()?)?;
    let size: [u8; 8] = bytes.get(at..at.checked_add(8)?)?.try_into().ok()?;
    let size = u64::from_le_bytes(size);
    let start = at + 8;
    let end = start.checked_add(usize::try_from(size).ok()?)?;
    Some((bytes.get(start..end)?, offset + 8 + size))
}

fn decode(vtk_type: &str, data: &[u8]) -> Option<Vec<f64>> {
    fn conv<const N: usize>(data: &[u8], f: impl Fn([u8; N]) -> f64) -> Option<Vec<f64>> {
        if !data.len().is_multiple_of(N) {
            return None;
        }
        data.chunks_exact(N)
            .map(|c| c.try_into().ok().map(&f))
            .collect()
    }
    match vtk_type {
        "Float64" => conv::<8>(data, f64::from_le_bytes),
        "Float32" => conv::<4>(data, |b| f64::from(f32::from_le_bytes(b))),
        "Int64" => conv::<8>(data, |b| i64::from_le_bytes(b) as f64),
        "Int32" => conv::<4>(data, |b| f64::from(i32::from_le_bytes(b))),
        "UInt8" => conv::<1>(data, |b| f64::from(b[0])),
        _ => None,
    }
}

fn find(haystack: &[u8], needle: &[u8]) -> Option<usize> {
    haystack.windows(needle.len()).position(|w| w == needle)
}

/// The value of `key="…"` among `attrs` (only double quotes, as `write_vtu` writes them).
fn attribute(attrs: &str, key: &str) -> Option<String> {
    let mut rest = attrs;
    while let Some(eq) = rest.find("=\"") {
        let k = rest[..eq].trim();
        let after = &rest[eq + 2..];
        let close = after.find('"')?;
        if k == key {
            return Some(after[..close].to_owned());
        }
        rest = &after[close + 1..];
    }
    None
}

fn parse_attr<T: std::str::FromStr>(
    path: &Path,
    value: &Option<String>,
    key: &str,
) -> io::Result<T> {
    value
        .as_deref()
        .and_then(|v| v.parse().ok())
        .ok_or_else(|| invalid_data(path, format!("missing or bad attribute {key}")))
}

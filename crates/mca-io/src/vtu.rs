//! ParaView output: VTK XML UnstructuredGrid files (`.vtu`) and PVD
//! collections (`.pvd`).
//!
//! A `.vtu` file is written with *raw appended* binary data: the XML header
//! describes every array with `format="appended"` and an `offset` into the
//! `<AppendedData encoding="raw">` section, which starts right after an `_`
//! marker. Each block there is an 8-byte little-endian byte count
//! (`header_type="UInt64"`) followed by the array's bytes, little-endian.
//!
//! Cells are either one `VTK_VERTEX` per point (particles) or `VTK_LINE`s
//! joining pairs of points (bonds). Connectivity and offsets are written as
//! `Int32` where every value fits, which takes a quarter off a frame of
//! pairs, and as `Int64`, like VTK itself, where one does not; VTK's
//! readers take either.
//!
//! Files are written through [`crate::atomic`], so ParaView never sees a
//! half-written frame.

use std::io::{self, Write};
use std::path::Path;

use crate::atomic::{write_atomic, write_atomic_with};

/// VTK cell type id of a single-point cell.
const VTK_VERTEX: u8 = 1;
/// VTK cell type id of a two-point line cell.
const VTK_LINE: u8 = 3;

/// Number of array elements converted to bytes per chunk when writing
/// appended data (64 Ki elements: at most 512 KiB of scratch for `f64`).
const CHUNK_ELEMS: usize = 1 << 16;

/// The values of one data array, borrowed from the caller or worked out
/// value by value as the file is written.
///
/// Values are stored component-interleaved: for a 3-component array the
/// slice is `[x0, y0, z0, x1, y1, z1, ...]`.
#[derive(Clone, Copy)]
pub enum ArrayData<'a> {
    /// 64-bit floats (VTK `Float64`).
    F64(&'a [f64]),
    /// 32-bit floats (VTK `Float32`).
    F32(&'a [f32]),
    /// Signed 32-bit integers (VTK `Int32`).
    I32(&'a [i32]),
    /// Unsigned bytes (VTK `UInt8`).
    U8(&'a [u8]),
    /// Unsigned 32-bit integers (VTK `UInt32`).
    U32(&'a [u32]),
    /// `len` 64-bit floats, value k worked out by the function when it is
    /// written (no array of them is held).
    F64With(usize, &'a (dyn Fn(usize) -> f64 + 'a)),
    /// `len` unsigned bytes worked out when written, like `F64With`.
    U8With(usize, &'a (dyn Fn(usize) -> u8 + 'a)),
}

impl std::fmt::Debug for ArrayData<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}[{}]", self.vtk_type(), self.len())
    }
}

impl ArrayData<'_> {
    /// Number of scalar values in the slice.
    pub fn len(&self) -> usize {
        match self {
            ArrayData::F64(d) => d.len(),
            ArrayData::F32(d) => d.len(),
            ArrayData::I32(d) => d.len(),
            ArrayData::U8(d) => d.len(),
            ArrayData::U32(d) => d.len(),
            ArrayData::F64With(n, _) | ArrayData::U8With(n, _) => *n,
        }
    }

    /// Whether the slice holds no values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// VTK type name used in the `type` attribute.
    fn vtk_type(&self) -> &'static str {
        match self {
            ArrayData::F64(_) | ArrayData::F64With(..) => "Float64",
            ArrayData::F32(_) => "Float32",
            ArrayData::I32(_) => "Int32",
            ArrayData::U8(_) | ArrayData::U8With(..) => "UInt8",
            ArrayData::U32(_) => "UInt32",
        }
    }

    /// Size of one value in bytes.
    fn elem_size(&self) -> usize {
        match self {
            ArrayData::F64(_) | ArrayData::F64With(..) => 8,
            ArrayData::F32(_) | ArrayData::I32(_) | ArrayData::U32(_) => 4,
            ArrayData::U8(_) | ArrayData::U8With(..) => 1,
        }
    }

    /// Size of the data in bytes (without the block header).
    fn byte_len(&self) -> usize {
        self.len() * self.elem_size()
    }
}

/// A named point or cell array.
///
/// `data.len()` must equal `components` times the number of points (for
/// point data) or cells (for cell data). Use 1 component for scalars, 3 for
/// vectors and 9 for full 3x3 tensors (row-major, ParaView's convention).
#[derive(Clone, Copy, Debug)]
pub struct DataArray<'a> {
    /// Array name shown in ParaView.
    pub name: &'a str,
    /// Values per point (or cell).
    pub components: usize,
    /// The values, component-interleaved.
    pub data: ArrayData<'a>,
}

/// The cells of a piece.
#[derive(Clone, Copy, Debug)]
pub enum Cells<'a> {
    /// one VTK_VERTEX cell per point
    Vertices,
    /// VTK_LINE cells, each joining two point indices
    Lines(&'a [[u32; 2]]),
    /// VTK_LINE cells, line k joining points `from[k]` and `to[k]` (the
    /// slices have the same length)
    LinesBetween(&'a [u32], &'a [u32]),
}

impl Cells<'_> {
    /// Number of cells, given the number of points.
    fn count(&self, n_points: usize) -> usize {
        match self {
            Cells::Vertices => n_points,
            Cells::Lines(l) => l.len(),
            Cells::LinesBetween(from, _) => from.len(),
        }
    }

    /// Number of points per cell.
    fn points_per_cell(&self) -> usize {
        match self {
            Cells::Vertices => 1,
            Cells::Lines(_) | Cells::LinesBetween(..) => 2,
        }
    }
}

/// One unstructured-grid piece: points, cells and the arrays attached to them.
#[derive(Clone, Debug)]
pub struct Piece<'a> {
    /// Point coordinates (m).
    pub points: &'a [[f64; 3]],
    /// The cells.
    pub cells: Cells<'a>,
    /// Arrays with one tuple per point.
    pub point_data: Vec<DataArray<'a>>,
    /// Arrays with one tuple per cell.
    pub cell_data: Vec<DataArray<'a>>,
}

/// Write one .vtu file. Writes to a temporary file beside `path` and renames
/// it into place (use atomic.rs).
///
/// # Panics
/// If an array's length is not its component count times the number of
/// points (point data) or cells (cell data), or a component count is zero.
/// In debug builds, also if a line refers to a point index out of range.
pub fn write_vtu(path: &Path, piece: &Piece) -> io::Result<()> {
    write_piece(path, piece, false)
}

/// Whether the cell arrays of a piece need `Int64`: a connectivity value
/// (a point index) or an offset (at most the connectivity's length) above
/// `i32::MAX`.
fn needs_int64(n_points: usize, n_conn: usize) -> bool {
    n_points.max(n_conn) > i32::MAX as usize
}

/// [`write_vtu`], with the cell arrays in `Int64` if they need it or if
/// `force_int64`, else in `Int32`.
fn write_piece(path: &Path, piece: &Piece, force_int64: bool) -> io::Result<()> {
    validate(piece);
    let n_points = piece.points.len();
    let n_cells = piece.cells.count(n_points);
    let n_conn = n_cells * piece.cells.points_per_cell();
    let wide = force_int64 || needs_int64(n_points, n_conn);
    let index_size = if wide { 8 } else { 4 };

    // Byte sizes of the appended blocks, in the order they are written.
    let mut sizes: Vec<usize> = Vec::new();
    sizes.extend(piece.point_data.iter().map(|a| a.data.byte_len()));
    sizes.extend(piece.cell_data.iter().map(|a| a.data.byte_len()));
    sizes.push(n_points * 3 * 8); // Points
    sizes.push(n_conn * index_size); // connectivity
    sizes.push(n_cells * index_size); // offsets
    sizes.push(n_cells); // types
    let mut offsets = Vec::with_capacity(sizes.len());
    let mut pos = 0usize;
    for s in &sizes {
        offsets.push(pos);
        pos += 8 + s;
    }

    let header = xml_header(piece, n_points, n_cells, &offsets, wide);

    write_atomic_with(path, |w| {
        w.write_all(header.as_bytes())?;
        let mut scratch = Vec::new();
        for a in piece.point_data.iter().chain(&piece.cell_data) {
            write_array(w, &mut scratch, &a.data)?;
        }
        write_slice(w, &mut scratch, piece.points.as_flattened())?;
        match piece.cells {
            Cells::Vertices => {
                let n = n_points as i64;
                write_index(w, &mut scratch, wide, n_points, 0..n)?;
                write_index(w, &mut scratch, wide, n_points, 1..=n)?;
                write_iter(w, &mut scratch, n_points, (0..n_cells).map(|_| VTK_VERTEX))?;
            }
            Cells::Lines(lines) => {
                write_lines(w, &mut scratch, wide, lines.iter().map(|l| (l[0], l[1])))?;
            }
            Cells::LinesBetween(from, to) => {
                write_lines(
                    w,
                    &mut scratch,
                    wide,
                    from.iter().copied().zip(to.iter().copied()),
                )?;
            }
        }
        w.write_all(b"\n  </AppendedData>\n</VTKFile>\n")
    })
}

/// The three cell blocks (connectivity, offsets, types) of lines joining
/// the given point indices.
fn write_lines(
    w: &mut dyn Write,
    scratch: &mut Vec<u8>,
    wide: bool,
    ends: impl ExactSizeIterator<Item = (u32, u32)>,
) -> io::Result<()> {
    let n_cells = ends.len();
    let conn = ends.flat_map(|(a, b)| [i64::from(a), i64::from(b)]);
    write_index(w, scratch, wide, 2 * n_cells, conn)?;
    let offs = (1..=n_cells as i64).map(|c| 2 * c);
    write_index(w, scratch, wide, n_cells, offs)?;
    write_iter(w, scratch, n_cells, (0..n_cells).map(|_| VTK_LINE))
}

/// Write a block of cell indices as `Int64` if `wide`, else as `Int32`
/// (the caller has checked with [`needs_int64`] that they fit).
fn write_index(
    w: &mut dyn Write,
    scratch: &mut Vec<u8>,
    wide: bool,
    count: usize,
    values: impl Iterator<Item = i64>,
) -> io::Result<()> {
    if wide {
        write_iter(w, scratch, count, values)
    } else {
        write_iter(w, scratch, count, values.map(|v| v as i32))
    }
}

/// Check array lengths (always) and line indices (debug builds only).
fn validate(piece: &Piece) {
    let n_points = piece.points.len();
    let n_cells = piece.cells.count(n_points);
    for (arrays, n, kind) in [
        (&piece.point_data, n_points, "points"),
        (&piece.cell_data, n_cells, "cells"),
    ] {
        for a in arrays {
            assert!(
                a.components > 0,
                "vtu array {:?}: components must be at least 1",
                a.name
            );
            assert_eq!(
                a.data.len(),
                n * a.components,
                "vtu array {:?}: length must be {} {} x {} components",
                a.name,
                n,
                kind,
                a.components
            );
        }
    }
    if let Cells::LinesBetween(from, to) = piece.cells {
        assert_eq!(
            from.len(),
            to.len(),
            "vtu lines: as many end points as start points"
        );
    }
    let in_range = |a: u32, b: u32| (a as usize) < n_points && (b as usize) < n_points;
    debug_assert!(
        match piece.cells {
            Cells::Vertices => true,
            Cells::Lines(lines) => lines.iter().all(|l| in_range(l[0], l[1])),
            Cells::LinesBetween(from, to) => from.iter().zip(to).all(|(&a, &b)| in_range(a, b)),
        },
        "vtu line refers to a point index >= {n_points}"
    );
}

/// Build the XML part of the file, up to and including the `_` that starts
/// the raw appended data.
fn xml_header(
    piece: &Piece,
    n_points: usize,
    n_cells: usize,
    offsets: &[usize],
    wide: bool,
) -> String {
    use std::fmt::Write as _;
    let mut off = offsets.iter();
    let mut next = || *off.next().expect("one offset per block");
    let mut s = String::with_capacity(2048);
    s.push_str("<?xml version=\"1.0\"?>\n");
    s.push_str(
        "<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" \
         header_type=\"UInt64\">\n",
    );
    s.push_str("  <UnstructuredGrid>\n");
    let _ = writeln!(
        s,
        "    <Piece NumberOfPoints=\"{n_points}\" NumberOfCells=\"{n_cells}\">"
    );
    for (tag, arrays) in [
        ("PointData", &piece.point_data),
        ("CellData", &piece.cell_data),
    ] {
        let _ = writeln!(s, "      <{tag}>");
        for a in arrays {
            let _ = writeln!(
                s,
                "        <DataArray type=\"{}\" Name=\"{}\" NumberOfComponents=\"{}\" \
                 format=\"appended\" offset=\"{}\"/>",
                a.data.vtk_type(),
                xml_escape(a.name),
                a.components,
                next()
            );
        }
        let _ = writeln!(s, "      </{tag}>");
    }
    s.push_str("      <Points>\n");
    let _ = writeln!(
        s,
        "        <DataArray type=\"Float64\" Name=\"Points\" NumberOfComponents=\"3\" \
         format=\"appended\" offset=\"{}\"/>",
        next()
    );
    s.push_str("      </Points>\n");
    s.push_str("      <Cells>\n");
    let index = if wide { "Int64" } else { "Int32" };
    for (ty, name) in [
        (index, "connectivity"),
        (index, "offsets"),
        ("UInt8", "types"),
    ] {
        let _ = writeln!(
            s,
            "        <DataArray type=\"{ty}\" Name=\"{name}\" format=\"appended\" offset=\"{}\"/>",
            next()
        );
    }
    s.push_str("      </Cells>\n");
    s.push_str("    </Piece>\n");
    s.push_str("  </UnstructuredGrid>\n");
    s.push_str("  <AppendedData encoding=\"raw\">\n   _");
    s
}

/// Escape a string for use inside a double-quoted XML attribute.
fn xml_escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            '\n' => out.push_str("&#10;"),
            '\r' => out.push_str("&#13;"),
            '\t' => out.push_str("&#9;"),
            c => out.push(c),
        }
    }
    out
}

/// A number that can be written as little-endian bytes.
trait LeBytes: Copy {
    /// Size in bytes.
    const SIZE: usize;
    /// Write `self` into `out` (exactly `SIZE` bytes).
    fn put(self, out: &mut [u8]);
}

/// Implement [`LeBytes`] for primitive numbers via `to_le_bytes`.
macro_rules! impl_le_bytes {
    ($($t:ty),*) => {$(
        impl LeBytes for $t {
            const SIZE: usize = std::mem::size_of::<$t>();
            #[inline(always)]
            fn put(self, out: &mut [u8]) {
                out.copy_from_slice(&self.to_le_bytes());
            }
        }
    )*};
}
impl_le_bytes!(f64, f32, i32, u32, i64, u8);

/// Write one appended block for an array.
fn write_array(w: &mut dyn Write, scratch: &mut Vec<u8>, data: &ArrayData) -> io::Result<()> {
    match *data {
        ArrayData::F64(d) => write_slice(w, scratch, d),
        ArrayData::F32(d) => write_slice(w, scratch, d),
        ArrayData::I32(d) => write_slice(w, scratch, d),
        ArrayData::U8(d) => write_slice(w, scratch, d),
        ArrayData::U32(d) => write_slice(w, scratch, d),
        ArrayData::F64With(n, f) => write_iter(w, scratch, n, (0..n).map(f)),
        ArrayData::U8With(n, f) => write_iter(w, scratch, n, (0..n).map(f)),
    }
}

/// Write one appended block (8-byte length, then the values) from a slice,
/// converting in chunks through `scratch`.
fn write_slice<T: LeBytes>(w: &mut dyn Write, scratch: &mut Vec<u8>, data: &[T]) -> io::Result<()> {
    w.write_all(&((data.len() * T::SIZE) as u64).to_le_bytes())?;
    for chunk in data.chunks(CHUNK_ELEMS) {
        scratch.clear();
        scratch.resize(chunk.len() * T::SIZE, 0);
        for (out, &v) in scratch.chunks_exact_mut(T::SIZE).zip(chunk) {
            v.put(out);
        }
        w.write_all(scratch)?;
    }
    Ok(())
}

/// Write one appended block of exactly `count` values produced by `values`.
fn write_iter<T: LeBytes>(
    w: &mut dyn Write,
    scratch: &mut Vec<u8>,
    count: usize,
    values: impl Iterator<Item = T>,
) -> io::Result<()> {
    w.write_all(&((count * T::SIZE) as u64).to_le_bytes())?;
    scratch.clear();
    scratch.resize(CHUNK_ELEMS.min(count) * T::SIZE, 0);
    let mut filled = 0;
    let mut written = 0;
    for v in values {
        v.put(&mut scratch[filled..filled + T::SIZE]);
        filled += T::SIZE;
        if filled == scratch.len() {
            w.write_all(scratch)?;
            written += filled;
            filled = 0;
        }
    }
    w.write_all(&scratch[..filled])?;
    written += filled;
    debug_assert_eq!(written, count * T::SIZE, "iterator length mismatch");
    Ok(())
}

/// One dataset of a PVD collection.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PvdEntry {
    /// Simulation time of the frame (s).
    pub time: f64,
    /// Path of the `.vtu` file, relative to the `.pvd` file's directory.
    pub file: String,
    /// Part number, to show several datasets (e.g. particles and bonds) at
    /// the same time step.
    pub part: u32,
}

/// Write a .pvd collection (atomic).
///
/// Times are written in Rust's shortest round-trip decimal form.
pub fn write_pvd(path: &Path, entries: &[PvdEntry]) -> io::Result<()> {
    use std::fmt::Write as _;
    let mut s = String::with_capacity(128 + entries.len() * 96);
    s.push_str("<?xml version=\"1.0\"?>\n");
    s.push_str("<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n");
    s.push_str("  <Collection>\n");
    for e in entries {
        debug_assert!(e.time.is_finite(), "pvd time must be finite");
        let _ = writeln!(
            s,
            "    <DataSet timestep=\"{}\" group=\"\" part=\"{}\" file=\"{}\"/>",
            e.time,
            e.part,
            xml_escape(&e.file)
        );
    }
    s.push_str("  </Collection>\n");
    s.push_str("</VTKFile>\n");
    write_atomic(path, s.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One `<DataArray .../>` tag as read back from a file.
    #[derive(Debug)]
    struct Tag {
        ty: String,
        name: String,
        components: usize,
        offset: usize,
    }

    /// Value of attribute `key` in `tag` (tags written by us use `"`).
    fn attr(tag: &str, key: &str) -> Option<String> {
        let pat = format!(" {key}=\"");
        let start = tag.find(&pat)? + pat.len();
        let end = tag[start..].find('"')? + start;
        Some(tag[start..end].to_string())
    }

    /// Parsed file: header tags, the piece counts and the appended bytes
    /// (starting right after the `_`).
    struct Parsed {
        header: String,
        tags: Vec<Tag>,
        n_points: usize,
        n_cells: usize,
        appended: Vec<u8>,
    }

    fn parse(bytes: &[u8]) -> Parsed {
        let marker = b"<AppendedData encoding=\"raw\">";
        let m = bytes
            .windows(marker.len())
            .position(|w| w == marker)
            .expect("AppendedData element");
        let underscore = m + bytes[m..].iter().position(|&b| b == b'_').unwrap();
        let header = std::str::from_utf8(&bytes[..underscore])
            .unwrap()
            .to_string();
        assert!(header.starts_with("<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\""));
        assert!(header.contains("byte_order=\"LittleEndian\""));
        assert!(header.contains("header_type=\"UInt64\""));
        let tail = b"\n  </AppendedData>\n</VTKFile>\n";
        assert!(bytes.ends_with(tail));
        let appended = bytes[underscore + 1..bytes.len() - tail.len()].to_vec();

        let piece = &header[header.find("<Piece ").unwrap()..];
        let piece = &piece[..piece.find('>').unwrap()];
        let n_points = attr(piece, "NumberOfPoints").unwrap().parse().unwrap();
        let n_cells = attr(piece, "NumberOfCells").unwrap().parse().unwrap();

        let mut tags = Vec::new();
        let mut rest = header.as_str();
        while let Some(i) = rest.find("<DataArray ") {
            let end = rest[i..].find("/>").unwrap() + i;
            let tag = &rest[i..end];
            assert_eq!(attr(tag, "format").as_deref(), Some("appended"));
            tags.push(Tag {
                ty: attr(tag, "type").unwrap(),
                name: attr(tag, "Name").unwrap(),
                components: attr(tag, "NumberOfComponents")
                    .map(|c| c.parse().unwrap())
                    .unwrap_or(1),
                offset: attr(tag, "offset").unwrap().parse().unwrap(),
            });
            rest = &rest[end..];
        }
        Parsed {
            header,
            tags,
            n_points,
            n_cells,
            appended,
        }
    }

    /// The data bytes of the block at `offset`, checking its length prefix.
    fn block(appended: &[u8], offset: usize) -> &[u8] {
        let len = u64::from_le_bytes(appended[offset..offset + 8].try_into().unwrap()) as usize;
        &appended[offset + 8..offset + 8 + len]
    }

    fn f64s(b: &[u8]) -> Vec<f64> {
        b.chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
            .collect()
    }

    fn i64s(b: &[u8]) -> Vec<i64> {
        b.chunks_exact(8)
            .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
            .collect()
    }

    /// The values of cell array `name` ("connectivity" or "offsets"), read
    /// as the type its tag names.
    fn indices(p: &Parsed, name: &str) -> Vec<i64> {
        let t = tag(p, name);
        let b = block(&p.appended, t.offset);
        match t.ty.as_str() {
            "Int64" => i64s(b),
            "Int32" => b
                .chunks_exact(4)
                .map(|c| i32::from_le_bytes(c.try_into().unwrap()).into())
                .collect(),
            other => panic!("{name} of type {other}"),
        }
    }

    /// Offsets must tile the appended section exactly: each block is an
    /// 8-byte length then that many bytes, and the next block starts there.
    fn check_offsets(p: &Parsed) {
        let mut expected = 0usize;
        for t in &p.tags {
            assert_eq!(t.offset, expected, "offset of {}", t.name);
            let len = block(&p.appended, t.offset).len();
            expected = t.offset + 8 + len;
        }
        assert_eq!(expected, p.appended.len(), "appended section size");
    }

    fn tag<'p>(p: &'p Parsed, name: &str) -> &'p Tag {
        p.tags.iter().find(|t| t.name == name).unwrap()
    }

    #[test]
    fn lines_piece_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("frame.vtu");
        let points = [[0.0, 0.0, 0.0], [1.5e-3, -2.0, 3.25], [7.0, 8.0, 9.0e10]];
        let lines = [[0u32, 1], [1, 2]];
        let radius = [0.1, 0.2, 0.3];
        let velocity: Vec<f64> = (0..9).map(|i| i as f64 * 0.5 - 1.0).collect();
        let stress: Vec<f32> = (0..27).map(|i| i as f32 * 1.25).collect();
        let id = [10i32, -20, 30];
        let broken = [0u8, 1];
        let bond_len = [1.0, 2.0];
        let piece = Piece {
            points: &points,
            cells: Cells::Lines(&lines),
            point_data: vec![
                DataArray {
                    name: "radius",
                    components: 1,
                    data: ArrayData::F64(&radius),
                },
                DataArray {
                    name: "velocity",
                    components: 3,
                    data: ArrayData::F64(&velocity),
                },
                DataArray {
                    name: "stress",
                    components: 9,
                    data: ArrayData::F32(&stress),
                },
                DataArray {
                    name: "id <&\">",
                    components: 1,
                    data: ArrayData::I32(&id),
                },
            ],
            cell_data: vec![
                DataArray {
                    name: "broken",
                    components: 1,
                    data: ArrayData::U8(&broken),
                },
                DataArray {
                    name: "length",
                    components: 1,
                    data: ArrayData::F64(&bond_len),
                },
            ],
        };
        write_vtu(&path, &piece).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let p = parse(&bytes);
        assert_eq!(p.n_points, 3);
        assert_eq!(p.n_cells, 2);
        assert!(p.header.contains("Name=\"id &lt;&amp;&quot;&gt;\""));
        let names: Vec<&str> = p.tags.iter().map(|t| t.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "radius",
                "velocity",
                "stress",
                "id &lt;&amp;&quot;&gt;",
                "broken",
                "length",
                "Points",
                "connectivity",
                "offsets",
                "types"
            ]
        );
        check_offsets(&p);

        let a = &p.appended;
        let t = tag(&p, "radius");
        assert_eq!((t.ty.as_str(), t.components), ("Float64", 1));
        assert_eq!(f64s(block(a, t.offset)), radius);
        let t = tag(&p, "velocity");
        assert_eq!((t.ty.as_str(), t.components), ("Float64", 3));
        assert_eq!(f64s(block(a, t.offset)), velocity);
        let t = tag(&p, "stress");
        assert_eq!((t.ty.as_str(), t.components), ("Float32", 9));
        let got: Vec<f32> = block(a, t.offset)
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect();
        assert_eq!(got, stress);
        let t = &p.tags[3];
        assert_eq!(t.ty, "Int32");
        let got: Vec<i32> = block(a, t.offset)
            .chunks_exact(4)
            .map(|c| i32::from_le_bytes(c.try_into().unwrap()))
            .collect();
        assert_eq!(got, id);
        let t = tag(&p, "broken");
        assert_eq!(t.ty, "UInt8");
        assert_eq!(block(a, t.offset), broken);
        assert_eq!(f64s(block(a, tag(&p, "length").offset)), bond_len);

        let t = tag(&p, "Points");
        assert_eq!((t.ty.as_str(), t.components), ("Float64", 3));
        assert_eq!(f64s(block(a, t.offset)), points.as_flattened());
        assert_eq!(tag(&p, "connectivity").ty, "Int32");
        assert_eq!(tag(&p, "offsets").ty, "Int32");
        assert_eq!(indices(&p, "connectivity"), [0, 1, 1, 2]);
        assert_eq!(indices(&p, "offsets"), [2, 4]);
        assert_eq!(block(a, tag(&p, "types").offset), [VTK_LINE; 2]);

        // Only the final file is left behind.
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 1);
    }

    #[test]
    fn computed_arrays_and_lines_between_write_what_slices_do() {
        let dir = tempfile::tempdir().unwrap();
        let points = [[0.0, 0.0, 0.0], [1.5e-3, -2.0, 3.25], [7.0, 8.0, 9.0e10]];
        let (from, to) = ([0u32, 2, 1], [1u32, 1, 0]);
        let lines = [[0u32, 1], [2, 1], [1, 0]];
        let speed = |c: usize| (c as f64).sin() * 1e-3;
        let code = |k: usize| [2u8, 0, 1][k];
        let velocity: Vec<f64> = (0..9).map(speed).collect();
        let state: Vec<u8> = (0..3).map(code).collect();
        let write = |name: &str, computed: bool| -> Vec<u8> {
            let path = dir.path().join(name);
            let piece = Piece {
                points: &points,
                cells: if computed {
                    Cells::LinesBetween(&from, &to)
                } else {
                    Cells::Lines(&lines)
                },
                point_data: vec![DataArray {
                    name: "velocity",
                    components: 3,
                    data: if computed {
                        ArrayData::F64With(9, &speed)
                    } else {
                        ArrayData::F64(&velocity)
                    },
                }],
                cell_data: vec![DataArray {
                    name: "state",
                    components: 1,
                    data: if computed {
                        ArrayData::U8With(3, &code)
                    } else {
                        ArrayData::U8(&state)
                    },
                }],
            };
            write_vtu(&path, &piece).unwrap();
            std::fs::read(&path).unwrap()
        };
        let (slices, computed) = (write("a.vtu", false), write("b.vtu", true));
        assert_eq!(slices, computed);
        let p = parse(&computed);
        assert_eq!(indices(&p, "connectivity"), [0, 1, 2, 1, 1, 0]);
        assert_eq!(
            f64s(block(&p.appended, tag(&p, "velocity").offset)),
            velocity
        );
    }

    #[test]
    #[should_panic(expected = "as many end points as start points")]
    fn lines_between_of_unequal_lengths_panic() {
        let dir = tempfile::tempdir().unwrap();
        let piece = Piece {
            points: &[[0.0; 3]; 2],
            cells: Cells::LinesBetween(&[0, 1], &[1]),
            point_data: vec![],
            cell_data: vec![],
        };
        let _ = write_vtu(&dir.path().join("x.vtu"), &piece);
    }

    #[test]
    fn vertices_piece_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v.vtu");
        let points = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]];
        let ids = [5u32, 6, 7];
        let piece = Piece {
            points: &points,
            cells: Cells::Vertices,
            point_data: vec![DataArray {
                name: "id",
                components: 1,
                data: ArrayData::U32(&ids),
            }],
            cell_data: vec![],
        };
        write_vtu(&path, &piece).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let p = parse(&bytes);
        assert_eq!((p.n_points, p.n_cells), (3, 3));
        check_offsets(&p);
        let a = &p.appended;
        let t = tag(&p, "id");
        assert_eq!(t.ty, "UInt32");
        let got: Vec<u32> = block(a, t.offset)
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes(c.try_into().unwrap()))
            .collect();
        assert_eq!(got, ids);
        assert_eq!(
            f64s(block(a, tag(&p, "Points").offset)),
            points.as_flattened()
        );
        assert_eq!(indices(&p, "connectivity"), [0, 1, 2]);
        assert_eq!(indices(&p, "offsets"), [1, 2, 3]);
        assert_eq!(block(a, tag(&p, "types").offset), [VTK_VERTEX; 3]);
    }

    #[test]
    fn empty_piece_is_valid() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("empty.vtu");
        let piece = Piece {
            points: &[],
            cells: Cells::Vertices,
            point_data: vec![DataArray {
                name: "r",
                components: 1,
                data: ArrayData::F64(&[]),
            }],
            cell_data: vec![],
        };
        write_vtu(&path, &piece).unwrap();
        let p = parse(&std::fs::read(&path).unwrap());
        assert_eq!((p.n_points, p.n_cells), (0, 0));
        check_offsets(&p);
        assert_eq!(p.appended.len(), 5 * 8);
    }

    #[test]
    fn large_arrays_cross_chunk_boundaries() {
        // More values than one conversion chunk, and not a multiple of it.
        let n = CHUNK_ELEMS + 123;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("big.vtu");
        let points: Vec<[f64; 3]> = (0..n).map(|i| [i as f64, 0.5, -(i as f64)]).collect();
        let scalar: Vec<f64> = (0..n).map(|i| (i as f64).sqrt()).collect();
        let piece = Piece {
            points: &points,
            cells: Cells::Vertices,
            point_data: vec![DataArray {
                name: "s",
                components: 1,
                data: ArrayData::F64(&scalar),
            }],
            cell_data: vec![],
        };
        write_vtu(&path, &piece).unwrap();
        let p = parse(&std::fs::read(&path).unwrap());
        check_offsets(&p);
        let a = &p.appended;
        assert_eq!(f64s(block(a, tag(&p, "s").offset)), scalar);
        assert_eq!(
            f64s(block(a, tag(&p, "Points").offset)),
            points.as_flattened()
        );
        let conn = indices(&p, "connectivity");
        assert!(conn.iter().enumerate().all(|(i, &c)| c == i as i64));
        let offs = indices(&p, "offsets");
        assert!(offs.iter().enumerate().all(|(i, &c)| c == i as i64 + 1));
    }

    #[test]
    fn cell_indices_are_int64_only_where_int32_cannot_hold_them() {
        let max = i32::MAX as usize;
        assert!(!needs_int64(max, max));
        assert!(needs_int64(max + 1, 2));
        assert!(needs_int64(3, max + 1));
        // The wide form holds the same cells, in twice the bytes.
        let dir = tempfile::tempdir().unwrap();
        let points = [[0.0; 3], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0]];
        let piece = Piece {
            points: &points,
            cells: Cells::LinesBetween(&[0, 2], &[1, 0]),
            point_data: vec![],
            cell_data: vec![],
        };
        let read = |force_int64: bool| {
            let path = dir.path().join(format!("wide_{force_int64}.vtu"));
            write_piece(&path, &piece, force_int64).unwrap();
            parse(&std::fs::read(&path).unwrap())
        };
        let (narrow, wide) = (read(false), read(true));
        for p in [&narrow, &wide] {
            check_offsets(p);
            assert_eq!(indices(p, "connectivity"), [0, 1, 2, 0]);
            assert_eq!(indices(p, "offsets"), [2, 4]);
        }
        assert_eq!(tag(&wide, "connectivity").ty, "Int64");
        assert_eq!(tag(&wide, "offsets").ty, "Int64");
        assert_eq!(wide.appended.len() - narrow.appended.len(), 6 * 4);
    }

    #[test]
    #[should_panic(expected = "length must be 2 points x 3 components")]
    fn wrong_point_array_length_panics() {
        let dir = tempfile::tempdir().unwrap();
        let points = [[0.0; 3]; 2];
        let v = [0.0; 5];
        let piece = Piece {
            points: &points,
            cells: Cells::Vertices,
            point_data: vec![DataArray {
                name: "v",
                components: 3,
                data: ArrayData::F64(&v),
            }],
            cell_data: vec![],
        };
        let _ = write_vtu(&dir.path().join("x.vtu"), &piece);
    }

    #[test]
    #[should_panic(expected = "length must be 1 cells x 1 components")]
    fn wrong_cell_array_length_panics() {
        let dir = tempfile::tempdir().unwrap();
        let points = [[0.0; 3]; 2];
        let lines = [[0u32, 1]];
        let c = [0u8; 2];
        let piece = Piece {
            points: &points,
            cells: Cells::Lines(&lines),
            point_data: vec![],
            cell_data: vec![DataArray {
                name: "c",
                components: 1,
                data: ArrayData::U8(&c),
            }],
        };
        let _ = write_vtu(&dir.path().join("x.vtu"), &piece);
    }

    #[test]
    fn pvd_lists_entries() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.pvd");
        let entries = [
            PvdEntry {
                time: 0.0,
                file: "frames/p_000000.vtu".into(),
                part: 0,
            },
            PvdEntry {
                time: 0.0,
                file: "frames/b_000000.vtu".into(),
                part: 1,
            },
            PvdEntry {
                time: 2.5e-7,
                file: "frames/p&q.vtu".into(),
                part: 0,
            },
        ];
        write_pvd(&path, &entries).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(
            text,
            "<?xml version=\"1.0\"?>\n\
             <VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n  \
             <Collection>\n    \
             <DataSet timestep=\"0\" group=\"\" part=\"0\" file=\"frames/p_000000.vtu\"/>\n    \
             <DataSet timestep=\"0\" group=\"\" part=\"1\" file=\"frames/b_000000.vtu\"/>\n    \
             <DataSet timestep=\"0.00000025\" group=\"\" part=\"0\" file=\"frames/p&amp;q.vtu\"/>\n  \
             </Collection>\n\
             </VTKFile>\n"
        );
        // Times read back exactly.
        let t: f64 = attr(text.lines().nth(5).unwrap(), "timestep")
            .unwrap()
            .parse()
            .unwrap();
        assert_eq!(t, 2.5e-7);
    }
}

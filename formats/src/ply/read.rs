//! Reading PLY point clouds back: the `vertex` element of an ascii or binary (little- or
//! big-endian) PLY file, as [`write_ply`](crate::ply::write_ply) writes it and as Open3D, MeshLab
//! and CloudCompare write it.
//!
//! Recognised vertex properties: `x y z` (required), `red green blue`, `nx ny nz` and `label`
//! (any scalar type; a label must be an integer in 0..=65535). Other scalar properties are read
//! and skipped. The vertices must come first, which is what every writer does. [`read_ply`]
//! ignores what follows them; [`read_ply_mesh`] also reads the `face` element right after them
//! (its `vertex_indices` or `vertex_index` list; polygons are split into triangle fans). A
//! `comment frame_id NAME` line sets the cloud's frame.

use std::io::{BufRead, Read};

/// Why a PLY file could not be read. Line numbers count header lines from 1.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlyReadError {
    #[error("reading the file: {0}")]
    Io(#[from] std::io::Error),
    /// The header is malformed or uses something this reader does not handle.
    #[error("header line {line}: {reason}")]
    Header { line: usize, reason: String },
    /// The vertex element lacks a required property (x, y or z, or one of a colour/normal triple).
    #[error("the vertex element has `{present}` but no `{missing}`")]
    MissingProperty { present: String, missing: String },
    /// The file ends before all vertices were read.
    #[error("the file ends inside vertex {vertex} of {count}")]
    Truncated { vertex: usize, count: usize },
    /// An ascii value does not parse, or a value does not fit its field.
    #[error("vertex {vertex}, property `{property}`: {reason}")]
    BadValue { vertex: usize, property: String, reason: String },
    /// A face is cut short, does not parse, has fewer than 3 corners or names a missing vertex.
    #[error("face {face}: {reason}")]
    BadFace { face: usize, reason: String },
}

/// The vertices and triangles of a PLY mesh.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PlyMesh {
    pub vertices: PlyCloud,
    /// Vertex indices, counter-clockwise as in the file.
    pub triangles: Vec<[u32; 3]>,
}

/// The vertices of a PLY file, in the layout of a `cellflow/PointCloud`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PlyCloud {
    /// From a `comment frame_id NAME` header line, else empty.
    pub frame_id: String,
    pub xyz: Vec<[f32; 3]>,
    pub colour: Option<Vec<[u8; 3]>>,
    pub normal: Option<Vec<[f32; 3]>>,
    pub label: Option<Vec<u16>>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Format {
    Ascii,
    BinaryLittle,
    BinaryBig,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(name: &str) -> Option<Scalar> {
        Some(match name {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn decode(self, bytes: &[u8], big: bool) -> f64 {
        macro_rules! num {
            ($t:ty) => {{
                let a = bytes.try_into().expect("slice of the scalar's size");
                (if big { <$t>::from_be_bytes(a) } else { <$t>::from_le_bytes(a) }) as f64
            }};
        }
        match self {
            Scalar::I8 => bytes[0] as i8 as f64,
            Scalar::U8 => bytes[0] as f64,
            Scalar::I16 => num!(i16),
            Scalar::U16 => num!(u16),
            Scalar::I32 => num!(i32),
            Scalar::U32 => num!(u32),
            Scalar::F32 => num!(f32),
            Scalar::F64 => num!(f64),
        }
    }
}

#[derive(Clone, Debug)]
struct Property {
    name: String,
    /// The value's type; for a list, the items' type.
    scalar: Scalar,
    /// For a list property: the type of its length.
    list: Option<Scalar>,
}

/// Where each recognised field sits among the vertex properties.
struct Columns {
    xyz: [usize; 3],
    colour: Option<[usize; 3]>,
    normal: Option<[usize; 3]>,
    label: Option<usize>,
}

fn triple(props: &[Property], names: [&str; 3], required: bool) -> Result<Option<[usize; 3]>, PlyReadError> {
    let found = names.map(|n| props.iter().position(|p| p.name == n));
    match found {
        [Some(a), Some(b), Some(c)] => Ok(Some([a, b, c])),
        [None, None, None] if !required => Ok(None),
        _ => {
            let present = names.iter().zip(found).filter(|(_, f)| f.is_some()).map(|(n, _)| *n).collect::<Vec<_>>();
            let missing = names.iter().zip(found).find(|(_, f)| f.is_none()).map(|(n, _)| *n).unwrap_or("x");
            Err(PlyReadError::MissingProperty {
                present: if present.is_empty() { "a vertex element".into() } else { present.join(" ") },
                missing: missing.into(),
            })
        }
    }
}

/// Reads the vertices of the PLY file in `input`.
pub fn read_ply(input: impl Read) -> Result<PlyCloud, PlyReadError> {
    Ok(read(input, false)?.vertices)
}

/// Reads the vertices and the faces (as triangles) of the PLY file in `input`; a file without
/// a `face` element is an error.
pub fn read_ply_mesh(input: impl Read) -> Result<PlyMesh, PlyReadError> {
    read(input, true)
}

fn read(input: impl Read, with_faces: bool) -> Result<PlyMesh, PlyReadError> {
    let mut reader = std::io::BufReader::new(input);
    let mut line_no = 0;
    let mut line = String::new();
    let mut next_line = |reader: &mut std::io::BufReader<_>, line: &mut String| -> Result<usize, PlyReadError> {
        line.clear();
        if reader.read_line(line)? == 0 {
            return Err(PlyReadError::Header { line: line_no + 1, reason: "the file ends before `end_header`".into() });
        }
        line_no += 1;
        Ok(line_no)
    };
    let header_error = |line: usize, reason: &str| PlyReadError::Header { line, reason: reason.to_string() };

    let n = next_line(&mut reader, &mut line)?;
    if line.trim_end() != "ply" {
        return Err(header_error(n, "not a PLY file (the first line is not `ply`)"));
    }
    let mut format = None;
    let mut frame_id = String::new();
    // (element name, count, properties); only what precedes and includes `vertex` matters.
    let mut elements: Vec<(String, usize, Vec<Property>, bool)> = Vec::new();
    loop {
        let n = next_line(&mut reader, &mut line)?;
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            ["end_header"] => break,
            ["format", kind, _version] => {
                format = Some(match *kind {
                    "ascii" => Format::Ascii,
                    "binary_little_endian" => Format::BinaryLittle,
                    "binary_big_endian" => Format::BinaryBig,
                    other => return Err(header_error(n, &format!("unknown format `{other}`"))),
                })
            }
            ["comment", "frame_id", name] => frame_id = name.to_string(),
            ["comment", ..] | ["obj_info", ..] | [] => {}
            ["element", name, count] => {
                let count = count.parse().map_err(|_| header_error(n, &format!("`{count}` is not a count")))?;
                elements.push((name.to_string(), count, Vec::new(), false));
            }
            ["property", "list", count, item, name] => {
                let types = Scalar::parse(count).zip(Scalar::parse(item));
                let (count, item) = types.ok_or_else(|| header_error(n, "unknown list property types"))?;
                match elements.last_mut() {
                    Some(e) => {
                        e.3 = true;
                        e.2.push(Property { name: name.to_string(), scalar: item, list: Some(count) });
                    }
                    None => return Err(header_error(n, "a property before any element")),
                }
            }
            ["property", kind, name] => {
                let scalar =
                    Scalar::parse(kind).ok_or_else(|| header_error(n, &format!("unknown property type `{kind}`")))?;
                match elements.last_mut() {
                    Some(e) => e.2.push(Property { name: name.to_string(), scalar, list: None }),
                    None => return Err(header_error(n, "a property before any element")),
                }
            }
            _ => return Err(header_error(n, &format!("cannot read `{}`", line.trim_end()))),
        }
    }
    let format = format.ok_or_else(|| header_error(line_no, "no `format` line"))?;
    let Some(vertex_index) = elements.iter().position(|e| e.0 == "vertex") else {
        return Err(header_error(line_no, "no `vertex` element"));
    };
    if vertex_index != 0 {
        return Err(header_error(line_no, "the `vertex` element must come first"));
    }
    let (_, count, props, has_list) = &elements[0];
    if *has_list {
        return Err(header_error(line_no, "list properties in the vertex element are not supported"));
    }
    let columns = Columns {
        xyz: triple(props, ["x", "y", "z"], true)?.expect("required"),
        colour: triple(props, ["red", "green", "blue"], false)?,
        normal: triple(props, ["nx", "ny", "nz"], false)?,
        label: props.iter().position(|p| p.name == "label"),
    };

    let mut cloud = PlyCloud {
        frame_id,
        xyz: Vec::with_capacity((*count).min(1 << 24)),
        colour: columns.colour.map(|_| Vec::new()),
        normal: columns.normal.map(|_| Vec::new()),
        label: columns.label.map(|_| Vec::new()),
    };
    let mut values = vec![0f64; props.len()];
    let stride: usize = props.iter().map(|p| p.scalar.size()).sum();
    let mut record = vec![0u8; stride];
    let mut text = String::new();
    for vertex in 0..*count {
        match format {
            Format::Ascii => {
                text.clear();
                if reader.read_line(&mut text)? == 0 {
                    return Err(PlyReadError::Truncated { vertex, count: *count });
                }
                let words: Vec<&str> = text.split_whitespace().collect();
                if words.len() < props.len() {
                    return Err(PlyReadError::Truncated { vertex, count: *count });
                }
                for ((value, word), prop) in values.iter_mut().zip(&words).zip(props) {
                    *value = word.parse().map_err(|_| PlyReadError::BadValue {
                        vertex,
                        property: prop.name.clone(),
                        reason: format!("`{word}` is not a number"),
                    })?;
                }
            }
            Format::BinaryLittle | Format::BinaryBig => {
                reader.read_exact(&mut record).map_err(|e| match e.kind() {
                    std::io::ErrorKind::UnexpectedEof => PlyReadError::Truncated { vertex, count: *count },
                    _ => PlyReadError::Io(e),
                })?;
                let mut at = 0;
                for (value, prop) in values.iter_mut().zip(props) {
                    let size = prop.scalar.size();
                    *value = prop.scalar.decode(&record[at..at + size], format == Format::BinaryBig);
                    at += size;
                }
            }
        }
        cloud.push(vertex, &values, props, &columns)?;
    }
    let mut triangles = Vec::new();
    if with_faces {
        let Some((_, faces, face_props, _)) = elements.get(1).filter(|e| e.0 == "face") else {
            return Err(header_error(line_no, "no `face` element after the vertices"));
        };
        triangles = read_faces(&mut reader, format, *faces, face_props, *count, line_no)?;
    }
    Ok(PlyMesh { vertices: cloud, triangles })
}

/// The `face` element as triangle fans, checked against `vertex_count`.
fn read_faces(
    reader: &mut impl BufRead,
    format: Format,
    count: usize,
    props: &[Property],
    vertex_count: usize,
    header_lines: usize,
) -> Result<Vec<[u32; 3]>, PlyReadError> {
    let Some(index_prop) =
        props.iter().position(|p| p.list.is_some() && matches!(p.name.as_str(), "vertex_indices" | "vertex_index"))
    else {
        return Err(PlyReadError::Header {
            line: header_lines,
            reason: "the `face` element has no `vertex_indices` list".into(),
        });
    };
    let mut triangles = Vec::with_capacity(count.min(1 << 24));
    let mut text = String::new();
    let mut corners: Vec<f64> = Vec::new();
    for face in 0..count {
        let bad = |reason: String| PlyReadError::BadFace { face, reason };
        let mut words: Vec<String> = Vec::new();
        let mut word_at = 0;
        if format == Format::Ascii {
            text.clear();
            if reader.read_line(&mut text)? == 0 {
                return Err(bad(format!("the file ends before face {face} of {count}")));
            }
            words = text.split_whitespace().map(str::to_string).collect();
        }
        // One value of `scalar`, from the line or the byte stream.
        let mut next = |scalar: Scalar| -> Result<f64, PlyReadError> {
            if format == Format::Ascii {
                let word = words.get(word_at).ok_or_else(|| bad("the line ends early".into()))?;
                word_at += 1;
                word.parse().map_err(|_| bad(format!("`{word}` is not a number")))
            } else {
                let mut bytes = [0u8; 8];
                let bytes = &mut bytes[..scalar.size()];
                reader.read_exact(bytes).map_err(|e| match e.kind() {
                    std::io::ErrorKind::UnexpectedEof => bad(format!("the file ends inside face {face} of {count}")),
                    _ => PlyReadError::Io(e),
                })?;
                Ok(scalar.decode(bytes, format == Format::BinaryBig))
            }
        };
        for (i, prop) in props.iter().enumerate() {
            match prop.list {
                None => {
                    next(prop.scalar)?;
                }
                Some(count_type) => {
                    let n = next(count_type)?;
                    if n.fract() != 0.0 || !(0.0..=1e6).contains(&n) {
                        return Err(bad(format!("{n} is not a corner count")));
                    }
                    corners.clear();
                    for _ in 0..n as usize {
                        corners.push(next(prop.scalar)?);
                    }
                    if i != index_prop {
                        continue;
                    }
                    if corners.len() < 3 {
                        return Err(bad(format!("{} corners; a face needs at least 3", corners.len())));
                    }
                    let mut ids = Vec::with_capacity(corners.len());
                    for &c in &corners {
                        if c.fract() != 0.0 || c < 0.0 || c >= vertex_count as f64 {
                            return Err(bad(format!("vertex index {c} is not one of the {vertex_count} vertices")));
                        }
                        ids.push(c as u32);
                    }
                    for k in 1..ids.len() - 1 {
                        triangles.push([ids[0], ids[k], ids[k + 1]]);
                    }
                }
            }
        }
    }
    Ok(triangles)
}

impl PlyCloud {
    fn push(&mut self, vertex: usize, values: &[f64], props: &[Property], c: &Columns) -> Result<(), PlyReadError> {
        let bad = |i: usize, reason: &str| PlyReadError::BadValue {
            vertex,
            property: props[i].name.clone(),
            reason: reason.to_string(),
        };
        let float = |i: usize| -> Result<f32, PlyReadError> {
            let v = values[i] as f32;
            if v.is_finite() { Ok(v) } else { Err(bad(i, "not a finite number")) }
        };
        let int = |i: usize, max: f64| -> Result<f64, PlyReadError> {
            let v = values[i];
            if v.fract() == 0.0 && (0.0..=max).contains(&v) {
                Ok(v)
            } else {
                Err(bad(i, &format!("{v} is not an integer in 0..={max}")))
            }
        };
        self.xyz.push([float(c.xyz[0])?, float(c.xyz[1])?, float(c.xyz[2])?]);
        if let (Some(cols), Some(out)) = (c.colour, self.colour.as_mut()) {
            out.push([int(cols[0], 255.0)? as u8, int(cols[1], 255.0)? as u8, int(cols[2], 255.0)? as u8]);
        }
        if let (Some(cols), Some(out)) = (c.normal, self.normal.as_mut()) {
            out.push([float(cols[0])?, float(cols[1])?, float(cols[2])?]);
        }
        if let (Some(col), Some(out)) = (c.label, self.label.as_mut()) {
            out.push(int(col, 65535.0)? as u16);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use cellflow_schemas::{PointCloud, PointCloudView};

    use super::*;
    use crate::ply::write_cloud;

    #[test]
    fn what_write_ply_writes_reads_back_equal() {
        let xyz = [[1.0f32, 2.0, 3.0], [-1.0, 0.5, 0.25], [0.0, 0.0, -7.5]];
        let normal = [[0.0f32, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]];
        let colour = [[255u8, 0, 7], [1, 2, 3], [9, 9, 9]];
        let label = [2u16, 101, 65535];
        let msg = PointCloud::from_slices("world", 0, &xyz, Some(&colour), Some(&normal), Some(&label)).unwrap();
        let mut bytes = Vec::new();
        write_cloud(&mut bytes, "", &PointCloudView::parse(&msg).unwrap()).unwrap();
        let cloud = read_ply(bytes.as_slice()).unwrap();
        assert_eq!(cloud.frame_id, "world");
        assert_eq!(cloud.xyz, xyz);
        assert_eq!(cloud.normal.unwrap(), normal);
        assert_eq!(cloud.colour.unwrap(), colour);
        assert_eq!(cloud.label.unwrap(), label);
    }

    #[test]
    fn ascii_with_doubles_extra_properties_and_faces() {
        let text = "ply\nformat ascii 1.0\nelement vertex 2\nproperty double x\nproperty double y\n\
                    property double z\nproperty float intensity\nproperty uchar label\n\
                    element face 1\nproperty list uchar int vertex_indices\nend_header\n\
                    0.5 1.5 -2 0.7 3\n1 2 3 0.1 100\n3 0 1 1\n";
        let cloud = read_ply(text.as_bytes()).unwrap();
        assert_eq!(cloud.xyz, [[0.5, 1.5, -2.0], [1.0, 2.0, 3.0]]);
        assert_eq!(cloud.label.unwrap(), [3, 100]);
        assert!(cloud.normal.is_none() && cloud.colour.is_none());
    }

    #[test]
    fn big_endian_binary() {
        let mut bytes = b"ply\nformat binary_big_endian 1.0\nelement vertex 1\nproperty float x\nproperty float y\n\
                          property float z\nproperty ushort label\nend_header\n"
            .to_vec();
        for v in [1.0f32, -2.0, 0.25] {
            bytes.extend(v.to_be_bytes());
        }
        bytes.extend(258u16.to_be_bytes());
        let cloud = read_ply(bytes.as_slice()).unwrap();
        assert_eq!(cloud.xyz, [[1.0, -2.0, 0.25]]);
        assert_eq!(cloud.label.unwrap(), [258]);
    }

    #[test]
    fn meshes_read_as_triangles_in_ascii_and_binary() {
        let ascii = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n\
                     element face 1\nproperty uchar flags\nproperty list uchar int vertex_indices\nend_header\n\
                     0 0 0\n1 0 0\n1 1 0\n0 1 0\n7 4 0 1 2 3\n";
        let mesh = read_ply_mesh(ascii.as_bytes()).unwrap();
        assert_eq!(mesh.vertices.xyz.len(), 4);
        assert_eq!(mesh.triangles, [[0, 1, 2], [0, 2, 3]]);
        let mut binary =
            b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
                           property float z\nelement face 1\nproperty list uchar uint vertex_indices\nend_header\n"
                .to_vec();
        for v in [0.0f32, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0] {
            binary.extend(v.to_le_bytes());
        }
        binary.push(3);
        for i in [2u32, 1, 0] {
            binary.extend(i.to_le_bytes());
        }
        assert_eq!(read_ply_mesh(binary.as_slice()).unwrap().triangles, [[2, 1, 0]]);
        // Cut short, or naming a vertex that is not there.
        let err = read_ply_mesh(&binary[..binary.len() - 2]).unwrap_err().to_string();
        assert!(err.contains("face 0: the file ends inside face 0 of 1"), "{err}");
        let n = binary.len();
        binary[n - 4..].copy_from_slice(&9u32.to_le_bytes());
        let err = read_ply_mesh(binary.as_slice()).unwrap_err().to_string();
        assert!(err.contains("vertex index 9 is not one of the 3 vertices"), "{err}");
        // A point cloud is not a mesh.
        let cloud = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n\
                     end_header\n0 0 0\n";
        assert!(read_ply_mesh(cloud.as_bytes()).unwrap_err().to_string().contains("no `face` element"));
    }

    #[test]
    fn bad_files_are_errors_that_say_where() {
        let header = "ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty float x\nproperty float y\n\
                      property float z\nend_header\n";
        let mut truncated = header.as_bytes().to_vec();
        truncated.extend([0u8; 12 + 5]);
        let err = read_ply(truncated.as_slice()).unwrap_err();
        assert!(matches!(err, PlyReadError::Truncated { vertex: 1, count: 2 }), "{err}");
        let err = read_ply("obj\n".as_bytes()).unwrap_err();
        assert!(err.to_string().contains("not a PLY file"), "{err}");
        let err = read_ply("ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n".as_bytes());
        assert!(err.unwrap_err().to_string().contains("no `y`"));
        let no_end = "ply\nformat ascii 1.0\nelement vertex 1\n";
        assert!(read_ply(no_end.as_bytes()).unwrap_err().to_string().contains("before `end_header`"));
        let bad_label = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n\
                         property float z\nproperty int label\nend_header\n0 0 0 -4\n";
        let err = read_ply(bad_label.as_bytes()).unwrap_err().to_string();
        assert!(err.contains("vertex 0, property `label`"), "{err}");
        let garbage = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n\
                       property float z\nend_header\n0 zero 0\n";
        assert!(read_ply(garbage.as_bytes()).unwrap_err().to_string().contains("`zero` is not a number"));
    }
}

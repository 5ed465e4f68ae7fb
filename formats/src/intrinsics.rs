//! Pinhole intrinsics in Open3D's `PinholeCameraIntrinsic` JSON form:
//! `{"width": W, "height": H, "intrinsic_matrix": [fx, 0, 0, 0, fy, 0, cx, cy, 1]}`, the 3x3
//! matrix K stored column-major (as Open3D writes it).

use std::path::{Path, PathBuf};

use cellflow_schemas::Intrinsics;
use serde::{Deserialize, Serialize};

/// Why an intrinsics file could not be read or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IntrinsicsError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    /// Not JSON, or JSON without the fields of Open3D's format.
    #[error("{}: not an Open3D PinholeCameraIntrinsic JSON: {source}", path.display())]
    Json { path: PathBuf, source: serde_json::Error },
    /// A matrix that is not a pinhole K (non-zero skew, last row not 0 0 1, bad focal length).
    #[error("{}: {reason}", path.display())]
    Invalid { path: PathBuf, reason: String },
}

#[derive(Serialize, Deserialize)]
struct Open3dIntrinsics {
    width: u32,
    height: u32,
    /// K column-major.
    intrinsic_matrix: [f64; 9],
}

/// Reads intrinsics from an Open3D `PinholeCameraIntrinsic` JSON file.
pub fn read_intrinsics_json(path: &Path) -> Result<Intrinsics, IntrinsicsError> {
    let text = std::fs::read_to_string(path).map_err(|source| IntrinsicsError::Io { path: path.into(), source })?;
    let file: Open3dIntrinsics =
        serde_json::from_str(&text).map_err(|source| IntrinsicsError::Json { path: path.into(), source })?;
    let k = file.intrinsic_matrix;
    // Column-major: k[3] is K[0][1] (skew), k[1], k[2], k[5] the zeros below the diagonal.
    let invalid = |reason: String| IntrinsicsError::Invalid { path: path.into(), reason };
    if k[1] != 0.0 || k[2] != 0.0 || k[5] != 0.0 || k[8] != 1.0 {
        return Err(invalid(format!(
            "intrinsic_matrix {k:?} is not column-major [fx,0,0, 0,fy,0, cx,cy,1] (last row must be 0 0 1)"
        )));
    }
    if k[3] != 0.0 {
        return Err(invalid(format!("skew {} is not supported (intrinsic_matrix[3] must be 0)", k[3])));
    }
    let intrinsics = Intrinsics { width: file.width, height: file.height, fx: k[0], fy: k[4], cx: k[6], cy: k[7] };
    intrinsics.validate().map_err(|e| invalid(e.to_string()))?;
    Ok(intrinsics)
}

/// Writes intrinsics as an Open3D `PinholeCameraIntrinsic` JSON file (pretty-printed).
pub fn write_intrinsics_json(path: &Path, intrinsics: &Intrinsics) -> Result<(), IntrinsicsError> {
    let i = intrinsics;
    let file = Open3dIntrinsics {
        width: i.width,
        height: i.height,
        intrinsic_matrix: [i.fx, 0.0, 0.0, 0.0, i.fy, 0.0, i.cx, i.cy, 1.0],
    };
    let mut text =
        serde_json::to_string_pretty(&file).map_err(|source| IntrinsicsError::Json { path: path.into(), source })?;
    text.push('\n');
    std::fs::write(path, text).map_err(|source| IntrinsicsError::Io { path: path.into(), source })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_open3d_layout() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("intrinsics.json");
        let k = Intrinsics { width: 160, height: 120, fx: 131.25, fy: 130.0, cx: 79.5, cy: 59.5 };
        write_intrinsics_json(&path, &k).unwrap();
        assert_eq!(read_intrinsics_json(&path).unwrap(), k);
        let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        assert_eq!(json["intrinsic_matrix"][6], 79.5, "cx is the 7th entry of the column-major K");
    }

    #[test]
    fn row_major_matrix_and_bad_json_are_named_errors() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("k.json");
        std::fs::write(&path, r#"{"width":4,"height":4,"intrinsic_matrix":[500,0,320,0,500,240,0,0,1]}"#).unwrap();
        let err = read_intrinsics_json(&path).unwrap_err();
        assert!(matches!(err, IntrinsicsError::Invalid { .. }) && err.to_string().contains("k.json"), "{err}");
        std::fs::write(&path, r#"{"width":4}"#).unwrap();
        assert!(matches!(read_intrinsics_json(&path), Err(IntrinsicsError::Json { .. })));
    }
}

//! `.pcd.bin` lidar sweeps: little-endian float32 x 5 per point
//! (x, y, z, intensity, ring) in the sensor frame.

use std::path::Path;

use super::error::LoadError;

/// A raw point in the LIDAR_TOP frame: `[x, y, z, intensity, ring]`.
pub type RawPoint = [f32; 5];

/// Read a `.pcd.bin` lidar sweep as raw points in the sensor frame.
pub fn read_pcd_bin(path: &Path) -> Result<Vec<RawPoint>, LoadError> {
    crate::files::regular_file(path).map_err(|problem| LoadError::NotAFile {
        path: path.to_path_buf(),
        problem,
    })?;
    let bytes = std::fs::read(path).map_err(|source| crate::files::FileError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    if bytes.len() % 20 != 0 {
        return Err(LoadError::Points {
            path: path.to_path_buf(),
            message: format!(
                "{} bytes is not a whole number of points (5 float32 = 20 bytes each)",
                bytes.len()
            ),
        });
    }
    Ok(bytes
        .chunks_exact(20)
        .map(|c| {
            std::array::from_fn(|i| {
                f32::from_le_bytes([c[4 * i], c[4 * i + 1], c[4 * i + 2], c[4 * i + 3]])
            })
        })
        .collect())
}

/// The bytes of a sweep, for writers.
pub fn encode_pcd_bin(points: &[RawPoint]) -> Vec<u8> {
    points
        .iter()
        .flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes()))
        .collect()
}

//! The nuScenes map expansion (`maps/expansion/<location>.json`): the
//! drivable-area, road-segment and lane polygons, in global metres.
//!
//! Only the layers saqa uses are read (`node`, `polygon`, `drivable_area`,
//! `road_segment`, `lane`); the real files' other layers are ignored.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::json_location::JsonLocation;
use serde::{Deserialize, Serialize};

#[derive(Debug, thiserror::Error)]
pub enum MapError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}:{line}:{column}: {message}", path.display())]
    Json {
        path: PathBuf,
        line: usize,
        column: usize,
        message: String,
    },
    #[error("{}: {layer} record {index} (token {token}): {message}", path.display())]
    Record {
        path: PathBuf,
        layer: &'static str,
        index: usize,
        token: String,
        message: String,
    },
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawNode {
    pub token: String,
    pub x: f64,
    pub y: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawHole {
    pub node_tokens: Vec<String>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawPolygon {
    pub token: String,
    pub exterior_node_tokens: Vec<String>,
    #[serde(default)]
    pub holes: Vec<RawHole>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawDrivableArea {
    pub token: String,
    pub polygon_tokens: Vec<String>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawPolygonRecord {
    pub token: String,
    pub polygon_token: String,
}

/// The layers of a map-expansion file that saqa reads.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawMapExpansion {
    #[serde(default)]
    pub version: String,
    pub node: Vec<RawNode>,
    pub polygon: Vec<RawPolygon>,
    pub drivable_area: Vec<RawDrivableArea>,
    #[serde(default)]
    pub road_segment: Vec<RawPolygonRecord>,
    #[serde(default)]
    pub lane: Vec<RawPolygonRecord>,
}

/// A polygon with holes, global frame, metres.
#[derive(Debug, Clone, PartialEq)]
pub struct MapPolygon {
    pub exterior: Vec<[f64; 2]>,
    pub holes: Vec<Vec<[f64; 2]>>,
}

/// The resolved polygons of one location.
#[derive(Debug, Clone)]
pub struct MapExpansion {
    pub location: String,
    /// All polygons of all `drivable_area` records, in file order.
    pub drivable_area: Vec<MapPolygon>,
    pub road_segments: Vec<MapPolygon>,
    pub lanes: Vec<MapPolygon>,
}

/// `DATAROOT/maps/expansion/<location>.json`.
pub fn path_for(dataroot: &Path, location: &str) -> PathBuf {
    dataroot
        .join("maps")
        .join("expansion")
        .join(format!("{location}.json"))
}

impl MapExpansion {
    pub fn load(dataroot: &Path, location: &str) -> Result<Self, MapError> {
        Self::load_file(&path_for(dataroot, location), location)
    }

    /// Read one map-expansion file.
    pub fn load_file(path: &Path, location: &str) -> Result<Self, MapError> {
        let path = path.to_path_buf();
        let bytes = std::fs::read(&path).map_err(|source| MapError::Io {
            path: path.clone(),
            source,
        })?;
        let raw: RawMapExpansion = serde_json::from_slice(&bytes).map_err(|e| {
            let at = JsonLocation::from(&e);
            MapError::Json {
                path: path.clone(),
                line: at.line,
                column: at.column,
                message: at.message,
            }
        })?;
        let err =
            |layer: &'static str, index: usize, token: &str, message: String| MapError::Record {
                path: path.clone(),
                layer,
                index,
                token: token.to_string(),
                message,
            };
        let nodes: HashMap<&str, [f64; 2]> = raw
            .node
            .iter()
            .map(|n| (n.token.as_str(), [n.x, n.y]))
            .collect();
        let mut polygons: HashMap<&str, MapPolygon> = HashMap::new();
        for (i, p) in raw.polygon.iter().enumerate() {
            let ring = |tokens: &[String]| -> Result<Vec<[f64; 2]>, MapError> {
                tokens
                    .iter()
                    .map(|t| {
                        nodes.get(t.as_str()).copied().ok_or_else(|| {
                            err(
                                "polygon",
                                i,
                                &p.token,
                                format!("node {t:?} is not in `node`"),
                            )
                        })
                    })
                    .collect()
            };
            let exterior = ring(&p.exterior_node_tokens)?;
            if exterior.len() < 3 {
                return Err(err(
                    "polygon",
                    i,
                    &p.token,
                    "exterior needs at least 3 nodes".into(),
                ));
            }
            let holes = p
                .holes
                .iter()
                .map(|h| ring(&h.node_tokens))
                .collect::<Result<_, _>>()?;
            polygons.insert(p.token.as_str(), MapPolygon { exterior, holes });
        }
        let resolve = |layer: &'static str, i: usize, token: &str, polygon: &str| {
            polygons.get(polygon).cloned().ok_or_else(|| {
                err(
                    layer,
                    i,
                    token,
                    format!("polygon {polygon:?} is not in `polygon`"),
                )
            })
        };
        let mut drivable_area = Vec::new();
        for (i, d) in raw.drivable_area.iter().enumerate() {
            for p in &d.polygon_tokens {
                drivable_area.push(resolve("drivable_area", i, &d.token, p)?);
            }
        }
        let road_segments = raw
            .road_segment
            .iter()
            .enumerate()
            .map(|(i, r)| resolve("road_segment", i, &r.token, &r.polygon_token))
            .collect::<Result<_, _>>()?;
        let lanes = raw
            .lane
            .iter()
            .enumerate()
            .map(|(i, r)| resolve("lane", i, &r.token, &r.polygon_token))
            .collect::<Result<_, _>>()?;
        Ok(MapExpansion {
            location: location.to_string(),
            drivable_area,
            road_segments,
            lanes,
        })
    }
}

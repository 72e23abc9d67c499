//! The nuScenes map expansion (`maps/expansion/<location>.json`): the
//! drivable-area, road-segment and lane polygons, in global metres.
//!
//! Only the layers saqa uses are read (`node`, `polygon`, `drivable_area`,
//! `road_segment`, `lane`); the real files' other layers (`road_block`,
//! `line`, `traffic_light`, ...) and keys are ignored, in any order. Real v1.3
//! files have polygons with a `null` token and records whose polygon token
//! is `null` or `""`: such records name no polygon and are counted in
//! [`MapExpansion::without_polygon`], not read. Versions below 1.3 are
//! refused, as nuscenes-devkit does.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::json_location::JsonLocation;
use serde::{Deserialize, Serialize};

/// Errors reading a map-expansion file ([`MapExpansion::load`]).
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    /// A file could not be read, or its JSON not parsed.
    #[error(transparent)]
    File(#[from] crate::files::FileError),
    /// The file's `version` is below 1.3, or not a version number (`path` is
    /// the file, `found` its version).
    #[error("{}: map expansion version {found:?}; saqa reads 1.3 and later (nuscenes-devkit refuses older files too)", path.display())]
    Version {
        /// The map-expansion file.
        path: PathBuf,
        /// The version the file states.
        found: String,
    },
    /// A record names a node or polygon that is not in the file, or a polygon has fewer than
    /// 3 exterior nodes.
    #[error("{}: {layer} record {index} (token {token}): {message}", path.display())]
    Record {
        /// The map-expansion file.
        path: PathBuf,
        /// The layer of the record: `polygon`, `drivable_area`, `road_segment` or `lane`.
        layer: &'static str,
        /// Position of the record in its layer, counted from 0.
        index: usize,
        /// Token of the record.
        token: String,
        /// What is wrong with the record.
        message: String,
    },
}

/// A `node` record: one point of the map that polygons are made of.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawNode {
    /// Token that polygons name the node by.
    pub token: String,
    /// Global x, metres.
    pub x: f64,
    /// Global y, metres.
    pub y: f64,
}

/// A hole of a polygon: a ring of nodes.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawHole {
    /// Tokens of the hole's nodes, in ring order.
    pub node_tokens: Vec<String>,
}

/// A `polygon` record: an exterior ring of nodes and its holes.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawPolygon {
    /// `null` in some real v1.3 polygons (nothing can name them).
    pub token: Option<String>,
    /// Tokens of the exterior's nodes, in ring order (at least 3 in a polygon with a token).
    pub exterior_node_tokens: Vec<String>,
    /// Rings cut out of the exterior (none when the key is absent).
    #[serde(default)]
    pub holes: Vec<RawHole>,
}

/// A `drivable_area` record: the polygons of one drivable area.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawDrivableArea {
    /// Token of the record.
    pub token: String,
    /// Tokens of its polygons; a `null` or `""` entry names none.
    pub polygon_tokens: Vec<Option<String>>,
}

/// A `road_segment` or `lane` record: a token and its one polygon.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawPolygonRecord {
    /// Token of the record.
    pub token: String,
    /// `null` or `""` when the record has no polygon.
    #[serde(default)]
    pub polygon_token: Option<String>,
}

/// The layers of a map-expansion file that saqa reads.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RawMapExpansion {
    /// The file's `version`, e.g. `1.3` (empty when absent; such a file is taken as current).
    #[serde(default)]
    pub version: String,
    /// The `node` layer: the points the polygons are made of.
    pub node: Vec<RawNode>,
    /// The `polygon` layer.
    pub polygon: Vec<RawPolygon>,
    /// The `drivable_area` layer.
    pub drivable_area: Vec<RawDrivableArea>,
    /// The `road_segment` layer (empty when absent).
    #[serde(default)]
    pub road_segment: Vec<RawPolygonRecord>,
    /// The `lane` layer (empty when absent).
    #[serde(default)]
    pub lane: Vec<RawPolygonRecord>,
}

/// A polygon with holes, global frame, metres.
pub type MapPolygon = crate::geometry::PolygonWithHoles;

/// The resolved polygons of one location.
#[derive(Debug, Clone)]
pub struct MapExpansion {
    /// The location the map was loaded for, e.g. `singapore-onenorth`.
    pub location: String,
    /// All polygons of all `drivable_area` records, in file order.
    pub drivable_area: Vec<MapPolygon>,
    /// The polygons of all `road_segment` records that name one, in file order.
    pub road_segments: Vec<MapPolygon>,
    /// The polygons of all `lane` records that name one, in file order.
    pub lanes: Vec<MapPolygon>,
    /// Records of the read layers that name no polygon (`null` or `""`).
    pub without_polygon: usize,
}

/// Whether a map expansion `version` ("1.3", "v1.3", "1.3.1") is 1.3 or later;
/// a file without one is taken as current.
fn version_at_least_1_3(version: &str) -> bool {
    let v = version.trim().trim_start_matches(['v', 'V']);
    if v.is_empty() {
        return true;
    }
    let mut parts = v.split('.').map(|p| p.parse::<u32>());
    match (parts.next(), parts.next()) {
        (Some(Ok(major)), Some(Ok(minor))) => (major, minor) >= (1, 3),
        (Some(Ok(major)), None) => major > 1,
        _ => false,
    }
}

/// `DATAROOT/maps/expansion/<location>.json`.
pub fn path_for(dataroot: &Path, location: &str) -> PathBuf {
    dataroot
        .join("maps")
        .join("expansion")
        .join(format!("{location}.json"))
}

impl MapExpansion {
    /// Read the map expansion of `location`: `DATAROOT/maps/expansion/<location>.json`.
    pub fn load(dataroot: &Path, location: &str) -> Result<Self, MapError> {
        Self::load_file(&path_for(dataroot, location), location)
    }

    /// Read one map-expansion file.
    pub fn load_file(path: &Path, location: &str) -> Result<Self, MapError> {
        let path = path.to_path_buf();
        let bytes = std::fs::read(&path).map_err(|source| crate::files::FileError::Io {
            path: path.clone(),
            source,
        })?;
        let raw: RawMapExpansion = serde_json::from_slice(&bytes).map_err(|e| {
            let at = JsonLocation::from(&e);
            crate::files::FileError::Json {
                path: path.clone(),
                line: at.line,
                column: at.column,
                message: at.message,
            }
        })?;
        if !version_at_least_1_3(&raw.version) {
            return Err(MapError::Version {
                path: path.clone(),
                found: raw.version.clone(),
            });
        }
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
            let Some(token) = p.token.as_deref() else {
                continue;
            };
            let ring = |tokens: &[String]| -> Result<Vec<[f64; 2]>, MapError> {
                tokens
                    .iter()
                    .map(|t| {
                        nodes.get(t.as_str()).copied().ok_or_else(|| {
                            err("polygon", i, token, format!("node {t:?} is not in `node`"))
                        })
                    })
                    .collect()
            };
            let exterior = ring(&p.exterior_node_tokens)?;
            if exterior.len() < 3 {
                return Err(err(
                    "polygon",
                    i,
                    token,
                    "exterior needs at least 3 nodes".into(),
                ));
            }
            let holes = p
                .holes
                .iter()
                .map(|h| ring(&h.node_tokens))
                .collect::<Result<_, _>>()?;
            polygons.insert(token, MapPolygon { exterior, holes });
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
        let named = |t: &Option<String>| t.as_deref().filter(|t| !t.is_empty()).map(str::to_string);
        let mut without_polygon = 0;
        let mut drivable_area = Vec::new();
        for (i, d) in raw.drivable_area.iter().enumerate() {
            for p in &d.polygon_tokens {
                match named(p) {
                    Some(p) => drivable_area.push(resolve("drivable_area", i, &d.token, &p)?),
                    None => without_polygon += 1,
                }
            }
        }
        let mut layer = |name: &'static str, records: &[RawPolygonRecord]| {
            let mut out = Vec::new();
            for (i, r) in records.iter().enumerate() {
                match named(&r.polygon_token) {
                    Some(p) => out.push(resolve(name, i, &r.token, &p)?),
                    None => without_polygon += 1,
                }
            }
            Ok::<_, MapError>(out)
        };
        let road_segments = layer("road_segment", &raw.road_segment)?;
        let lanes = layer("lane", &raw.lane)?;
        Ok(MapExpansion {
            location: location.to_string(),
            drivable_area,
            road_segments,
            lanes,
            without_polygon,
        })
    }
}

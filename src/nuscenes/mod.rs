//! The nuScenes reader: the 13 tables as typed records, a token index per
//! table, and the ONE place where global -> ego -> sensor happens
//! ([`NuScenes::build_keyframe`]). Lyft Level 5 tables load through the same code.

mod cache;
mod compact;
mod db;
mod error;
pub mod map_expansion;
mod pcd;
mod scene;
mod stream;
pub mod tables;
mod token;

pub use compact::{
    AnnotationRow, AnnotationTable, EgoPoseRow, EgoPoseTable, SampleDataRow, SampleDataTable,
};
pub use db::{
    AUTO_CACHE_MIN_BYTES, CacheStatus, LoadOptions, LoadReport, NuScenes, Table, TableCache,
};
pub use error::{LoadError, RecordProblem, SceneError};
pub use pcd::{RawPoint, encode_pcd_bin, read_pcd_bin};
pub use scene::{KeyframeOptions, sweep_points_in_ego};
pub use tables::{Record, TABLE_NAMES};
pub use token::Token;

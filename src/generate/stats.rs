//! `saqa stats`: what a generated dataset holds (counts per task and class,
//! SP-01's Yes/No balance, distance histograms, cameras used).

use std::collections::BTreeMap;
use std::io::BufRead;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::QaRecord;
use crate::tasks::{ObjectTarget, Target, TaskId};

/// What `saqa stats` reports about a set of QA records.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct DatasetStats {
    /// Records read.
    pub records: usize,
    /// Distinct samples among them.
    pub samples: usize,
    /// Records per task.
    pub per_task: BTreeMap<TaskId, usize>,
    /// Target objects by class (every object an answer names).
    pub per_class: BTreeMap<String, usize>,
    /// SP-01 answers.
    pub sp01_yes: usize,
    /// SP-01 answers that are "No" (the point is not drivable).
    pub sp01_no: usize,
    /// Target objects by BEV distance group, per task.
    pub object_ranges: BTreeMap<TaskId, BTreeMap<&'static str, usize>>,
    /// SR-03 distances in 10 m bins ("0-10", ...).
    pub sr03_distance_bins: BTreeMap<String, usize>,
    /// SR-01 objects per lane: "0", "1", "2", "3+".
    pub sr01_objects_per_lane: BTreeMap<String, usize>,
    /// SR-04 horizons, seconds as written.
    pub sr04_horizons: BTreeMap<String, usize>,
    /// Cameras the questions point into, and cameras with rendered prompts.
    pub question_cameras: BTreeMap<String, usize>,
    /// Rendered images per camera (one per record and prompted camera).
    pub rendered_cameras: BTreeMap<String, usize>,
}

/// Why a `qa.jsonl` file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum StatsError {
    /// The file could not be opened or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// A non-blank line is not a QA record.
    #[error("{}:{line}: {message}", path.display())]
    Record {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// Why the line is not a record.
        message: String,
    },
}

/// Read `qa.jsonl` (every line must be a record; the first bad one is an error naming its line).
pub fn read_qa(path: &Path) -> Result<Vec<QaRecord>, StatsError> {
    qa_records(path)?.map(|r| r.map(|(_, r)| r)).collect()
}

/// The records of a `qa.jsonl` one at a time, each with its 1-based line
/// number (blank lines are skipped). A line that is not UTF-8 or not a QA
/// record is an error naming it; so is a record that does not hold each of
/// the six cameras exactly once.
pub fn qa_records(
    path: &Path,
) -> Result<impl Iterator<Item = Result<(usize, QaRecord), StatsError>>, StatsError> {
    let file = std::fs::File::open(path).map_err(|source| StatsError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let path = path.to_path_buf();
    let mut lines = std::io::BufReader::new(file).split(b'\n').enumerate();
    Ok(std::iter::from_fn(move || {
        loop {
            let (i, line) = lines.next()?;
            let bad = |message: String| StatsError::Record {
                path: path.clone(),
                line: i + 1,
                message,
            };
            let line = match line {
                Ok(l) => l,
                Err(source) => {
                    return Some(Err(StatsError::Io {
                        path: path.clone(),
                        source,
                    }));
                }
            };
            let Ok(line) = std::str::from_utf8(&line) else {
                return Some(Err(bad("the line is not UTF-8 text".into())));
            };
            if line.trim().is_empty() {
                continue;
            }
            let r: QaRecord = match serde_json::from_str(line) {
                Ok(r) => r,
                Err(e) => return Some(Err(bad(format!("not a QA record: {e}")))),
            };
            let cameras: Vec<&str> = r.images.iter().map(|i| i.camera.name()).collect();
            let each_once = crate::scene::CameraChannel::ALL
                .iter()
                .all(|c| cameras.iter().filter(|n| **n == c.name()).count() == 1);
            if cameras.len() != 6 || !each_once {
                return Some(Err(bad(format!(
                    "record {:?} has {} images ({}); a QA record holds each of the six cameras once",
                    r.id,
                    cameras.len(),
                    cameras.join(", ")
                ))));
            }
            return Some(Ok((i + 1, r)));
        }
    }))
}

impl DatasetStats {
    /// Count what `records` hold.
    pub fn of(records: &[QaRecord]) -> DatasetStats {
        let mut s = DatasetStats {
            records: records.len(),
            ..Default::default()
        };
        let mut samples: Vec<&str> = records.iter().map(|r| r.sample_token.as_str()).collect();
        samples.sort();
        samples.dedup();
        s.samples = samples.len();
        for r in records {
            *s.per_task.entry(r.task).or_default() += 1;
            for img in r.images.iter().filter(|i| i.rendered) {
                *s.rendered_cameras
                    .entry(img.camera.name().to_string())
                    .or_default() += 1;
            }
            let mut objects: Vec<&ObjectTarget> = Vec::new();
            match &r.target {
                Target::DrivablePoint { drivable, .. } => {
                    if *drivable {
                        s.sp01_yes += 1
                    } else {
                        s.sp01_no += 1
                    }
                }
                Target::Object { object } => objects.push(object),
                Target::LaneObjects {
                    objects: listed, ..
                } => {
                    let key = if listed.len() >= 3 {
                        "3+".to_string()
                    } else {
                        listed.len().to_string()
                    };
                    *s.sr01_objects_per_lane.entry(key).or_default() += 1;
                    objects.extend(listed);
                }
                Target::NearestInSector { object, .. } => objects.push(object),
                Target::Distance {
                    objects: pair,
                    distance_m,
                } => {
                    let lo = (distance_m / 10.0).floor() as i64 * 10;
                    *s.sr03_distance_bins
                        .entry(format!("{lo:03}-{:03}", lo + 10))
                        .or_default() += 1;
                    objects.extend(pair.iter());
                }
                Target::FuturePosition { object, dt_s, .. } => {
                    *s.sr04_horizons.entry(format!("{dt_s:.1}")).or_default() += 1;
                    objects.push(object);
                }
            }
            for o in objects {
                *s.per_class.entry(o.class.name().to_string()).or_default() += 1;
                let d = o.center[0].hypot(o.center[1]);
                *s.object_ranges
                    .entry(r.task)
                    .or_default()
                    .entry(crate::scene::DistanceRange::of(d).name())
                    .or_default() += 1;
                if let Some(c) = &o.camera {
                    *s.question_cameras.entry(c.name().to_string()).or_default() += 1;
                }
            }
        }
        s
    }
}

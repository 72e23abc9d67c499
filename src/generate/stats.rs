//! `saqa stats`: what a generated dataset holds (counts per task and class,
//! SP-01's Yes/No balance, distance histograms, cameras used).

use std::collections::BTreeMap;
use std::io::BufRead;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::record::QaRecord;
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

/// The counts a run's balance is judged by: pairs per task and SP-01's answers.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Balance {
    /// Pairs per task.
    pub per_task: BTreeMap<TaskId, usize>,
    /// SP-01 answers "Yes".
    pub sp01_yes: usize,
    /// SP-01 answers "No".
    pub sp01_no: usize,
}

/// A binary answer more one way than this is lopsided.
pub const LOPSIDED_ANSWER: f64 = 0.8;
/// A task with fewer pairs than this fraction of the largest task's is lopsided.
pub const LOPSIDED_TASK: f64 = 0.01;

impl Balance {
    /// Add one record.
    pub fn add(&mut self, r: &QaRecord) {
        *self.per_task.entry(r.task).or_default() += 1;
        if let Target::DrivablePoint { drivable, .. } = r.target {
            if drivable {
                self.sp01_yes += 1;
            } else {
                self.sp01_no += 1;
            }
        }
    }

    /// The balance of a `qa.jsonl`, read one record at a time.
    pub fn of_file(path: &Path) -> Result<Balance, StatsError> {
        let mut b = Balance::default();
        for r in qa_records(path)? {
            b.add(&r?.1);
        }
        Ok(b)
    }

    /// SP-01's answers: (Yes, No).
    pub fn sp01_answers(&self) -> (usize, usize) {
        (self.sp01_yes, self.sp01_no)
    }

    /// A note when a run asked SP-01 for a fraction of Yes (`wanted`) and
    /// its answers are more than 5 points away from it: each pair draws its
    /// wanted answer by chance, and samples without it are skipped, so a
    /// small run lands near the fraction, not on it.
    pub fn sp01_note(&self, wanted: Option<f64>) -> Option<String> {
        let p = wanted?;
        let total = self.sp01_yes + self.sp01_no;
        let share = self.sp01_yes as f64 / total.max(1) as f64;
        (total > 0 && (share - p).abs() > 0.05).then(|| {
            format!(
                "SP-01 answers are {:.1} % Yes ({} of {total}) with --sp01-yes {p}: each pair \
                 draws its wanted answer by chance and samples without it are skipped, so a run \
                 of {total} pairs lands near the fraction, not on it",
                100.0 * share,
                self.sp01_yes
            )
        })
    }

    /// What is lopsided, each with the option that fixes it: SP-01's
    /// answers more than 80 % one way, a task with under 1 % of the largest
    /// task's pairs.
    pub fn warnings(&self) -> Vec<String> {
        let mut out = Vec::new();
        let total = self.sp01_yes + self.sp01_no;
        if total > 0 {
            let (word, n) = if self.sp01_yes >= self.sp01_no {
                ("Yes", self.sp01_yes)
            } else {
                ("No", self.sp01_no)
            };
            let share = n as f64 / total as f64;
            if share > LOPSIDED_ANSWER {
                out.push(format!(
                    "SP-01 answers are {:.1} % {word} ({n} of {total}): a model scores that by \
                     answering {word} without looking; --sp01-yes 0.5 (sp01_yes=0.5) balances them",
                    100.0 * share
                ));
            }
        }
        if let Some((big, &most)) = self.per_task.iter().max_by_key(|(_, n)| **n) {
            for (t, &n) in &self.per_task {
                if (n as f64) < LOPSIDED_TASK * most as f64 {
                    out.push(format!(
                        "{} has {n} pairs, under 1 % of {}'s {most}: generate it in a run of its \
                         own (--tasks {}); more draws per sample (--per-sample {}=N) add pairs \
                         only where its samples have distinct choices left (see its skips)",
                        t.code(),
                        big.code(),
                        t.code(),
                        t.code()
                    ));
                }
            }
        }
        out
    }
}

impl DatasetStats {
    /// The counts its balance is judged by (see [`Balance::warnings`]).
    pub fn balance(&self) -> Balance {
        Balance {
            per_task: self.per_task.clone(),
            sp01_yes: self.sp01_yes,
            sp01_no: self.sp01_no,
        }
    }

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lopsided_answers_and_tasks_are_named_with_their_fix() {
        let mut b = Balance::default();
        b.per_task.insert(TaskId::Sp01, 500);
        b.per_task.insert(TaskId::Sr04, 4);
        b.per_task.insert(TaskId::Sr03, 5);
        (b.sp01_yes, b.sp01_no) = (401, 99);
        let w = b.warnings();
        assert_eq!(w.len(), 2, "{w:?}");
        assert!(
            w[0].contains("80.2 % Yes") && w[0].contains("--sp01-yes 0.5"),
            "{w:?}"
        );
        assert!(
            w[1].starts_with("SR-04 has 4 pairs") && w[1].contains("SP-01's 500"),
            "{w:?}"
        );
        // At the limits: 80 % one way and 1 % of the largest are not lopsided.
        (b.sp01_yes, b.sp01_no) = (400, 100);
        b.per_task.insert(TaskId::Sr04, 5);
        assert!(b.warnings().is_empty(), "{:?}", b.warnings());
        (b.sp01_yes, b.sp01_no) = (20, 480);
        assert!(b.warnings()[0].contains("96.0 % No"));
    }
}

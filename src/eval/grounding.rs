//! `saqa eval grounding`: rotated BEV IoU between the box parsed from each
//! answer and the GT box, mean per distance group, mIoU = the plain mean of
//! the group means (over the groups that have records), class accuracy.
//! Unparsed, missing or unreadable predictions score IoU 0 and are counted.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::input::{
    InputError, JsonLines, Prediction, Problem, join_answers, read_jsonl, unique_records,
};
use super::parse::parse_object;
use crate::bench::grounding::DistanceRange;
use crate::bench::grounding::{GroundingRecord, GroundingTarget};
use crate::geometry::{BevBox, bev_iou};

/// The score of one BEV distance group.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RangeScore {
    /// Benchmark records scored in the group.
    pub count: usize,
    /// Mean BEV IoU over the group's records (unparsed and missing predictions count 0); 0 when
    /// the group is empty.
    pub miou: f64,
}

/// What `saqa eval grounding` reports.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct GroundingReport {
    /// Plain mean of the group means, over the groups that have records (`docs/src/evaluation.md`).
    pub miou: f64,
    /// Benchmark records scored: those in a known distance group with a valid GT box.
    pub n: usize,
    /// Scored records with no box read from their prediction (missing ones included): IoU 0.
    pub n_unparsed: usize,
    /// Parsed without class or height (the partial fallback).
    pub n_partial: usize,
    /// Benchmark records with no prediction.
    pub n_missing: usize,
    /// Fraction of the `n` records whose parsed class is the GT class (unparsed count as wrong).
    pub class_accuracy: f64,
    /// Each distance group ("0-15", "15-30", "30-45", "45-inf"), all four always present.
    pub ranges: BTreeMap<DistanceRange, RangeScore>,
    /// Lines and records of both files that could not be used, and why.
    pub problems: Vec<Problem>,
}

/// The IoU of a predicted answer against a GT box (0 when unparsed), and its parse.
pub fn score_answer(
    target: &GroundingTarget,
    prediction: &str,
) -> (f64, Option<super::parse::ParsedObject>) {
    let Some(p) = parse_object(prediction) else {
        return (0.0, None);
    };
    let gt = BevBox::from_center_size_yaw_deg(target.center, target.size_lwh, target.yaw_deg);
    (bev_iou(&gt, &p.bev_box()), Some(p))
}

/// mIoU from (BEV distance, IoU) pairs: per-group means, then their plain mean.
pub fn miou_by_range(items: &[(DistanceRange, f64)]) -> (f64, BTreeMap<DistanceRange, RangeScore>) {
    let mut ranges: BTreeMap<DistanceRange, RangeScore> = BTreeMap::new();
    let mut sums: BTreeMap<DistanceRange, (usize, f64)> = BTreeMap::new();
    for (range, iou) in items {
        let e = sums.entry(*range).or_default();
        e.0 += 1;
        e.1 += iou;
    }
    let mut means = Vec::new();
    for name in DistanceRange::ALL {
        let (count, sum) = sums.get(&name).copied().unwrap_or_default();
        let miou = if count > 0 { sum / count as f64 } else { 0.0 };
        if count > 0 {
            means.push(miou);
        }
        ranges.insert(name, RangeScore { count, miou });
    }
    let miou = if means.is_empty() {
        0.0
    } else {
        means.iter().sum::<f64>() / means.len() as f64
    };
    (miou, ranges)
}

/// Evaluate `predictions` (benchmark records with a `prediction`, or `{id,
/// prediction}` records when `bench` is given).
pub fn evaluate(predictions: &Path, bench: Option<&Path>) -> Result<GroundingReport, InputError> {
    let pred_lines = read_jsonl(predictions)?;
    let bench_lines = match bench {
        Some(b) => Some(read_jsonl(b)?),
        None => None,
    };
    Ok(evaluate_lines(&pred_lines, bench_lines.as_ref()))
}

/// [`evaluate`] on records already read (from a file or given in memory).
pub fn evaluate_lines(pred_lines: &JsonLines, bench_lines: Option<&JsonLines>) -> GroundingReport {
    let bench = bench_lines;
    let mut problems = Vec::new();
    problems.extend(pred_lines.problems.iter().cloned());
    let mut records: Vec<GroundingRecord> = Vec::new();

    let record_source = bench_lines.map_or(&pred_lines.records, |b| &b.records);
    let record_file = bench_lines.map_or(&pred_lines.file, |b| &b.file).clone();
    if let Some(b) = bench_lines {
        problems.extend(b.problems.iter().cloned());
    }
    let (found, first_line) = unique_records::<GroundingRecord>(
        record_source,
        &record_file,
        "grounding benchmark record",
        |r| &r.id,
        &mut problems,
    );
    // A record that belongs to no distance group (it does not read as a
    // record), or whose GT box is not a box, cannot be scored: listed and
    // left out (not counted in `n`).
    for r in found {
        let t = &r.target;
        let why = if !t.size_lwh.iter().all(|v| v.is_finite() && *v > 0.0)
            || !t.center.iter().chain([&t.yaw_deg]).all(|v| v.is_finite())
        {
            Some(format!(
                "target box (centre {:?}, size {:?}, yaw {}) needs finite numbers and positive sizes",
                t.center, t.size_lwh, t.yaw_deg
            ))
        } else {
            None
        };
        match why {
            Some(message) => problems.push(Problem {
                file: record_file.clone(),
                line: first_line.get(&r.id).copied().unwrap_or(0),
                message: format!("benchmark record {:?}: {message}; left out", r.id),
            }),
            None => records.push(r),
        }
    }
    // The records kept (a left-out record's id is not in the benchmark).
    let kept: HashMap<String, usize> = records
        .iter()
        .map(|r| (r.id.clone(), first_line.get(&r.id).copied().unwrap_or(0)))
        .collect();
    let answers = join_answers(
        pred_lines,
        &kept,
        bench.map(|_| "the benchmark"),
        &mut problems,
    );

    let mut report = GroundingReport {
        n: records.len(),
        ..Default::default()
    };
    let mut items = Vec::with_capacity(records.len());
    let mut correct_class = 0;
    for r in &records {
        let (iou, parsed) = match answers.get(&r.id) {
            Some(Prediction { value: Some(p), .. }) => score_answer(&r.target, p),
            Some(Prediction { value: None, .. }) => (0.0, None),
            None => {
                report.n_missing += 1;
                (0.0, None)
            }
        };
        match parsed {
            None => report.n_unparsed += 1,
            Some(p) => {
                if !p.is_full() {
                    report.n_partial += 1;
                }
                if p.class == Some(r.target.class) {
                    correct_class += 1;
                }
            }
        }
        items.push((r.range, iou));
    }
    let (miou, ranges) = miou_by_range(&items);
    report.miou = miou;
    report.ranges = ranges;
    report.class_accuracy = if records.is_empty() {
        0.0
    } else {
        correct_class as f64 / records.len() as f64
    };
    report.problems = problems;
    report
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spec_miou_example() {
        let d = [3.0, 14.99, 15.0, 29.0, 31.0, 44.0, 60.0];
        let iou = [0.8, 0.6, 0.5, 0.3, 0.2, 0.0, 0.1];
        let items: Vec<(DistanceRange, f64)> = d
            .iter()
            .zip(iou)
            .map(|(d, i)| (DistanceRange::of(*d), i))
            .collect();
        let (miou, ranges) = miou_by_range(&items);
        let means: Vec<f64> = DistanceRange::ALL.iter().map(|r| ranges[r].miou).collect();
        for (m, e) in means.iter().zip([0.7, 0.4, 0.1, 0.1]) {
            assert!((m - e).abs() < 1e-12, "{means:?}");
        }
        assert!((miou - 0.325).abs() < 1e-12);
    }
}

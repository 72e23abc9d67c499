//! `saqa eval grounding|planning|language|qa`: paper-style tables on a
//! terminal, or one JSON object with the same numbers as raw fractions.

use std::path::PathBuf;

use serde::Serialize;

use saqa::eval::input::Problem;
use saqa::eval::{grounding, language, planning, qa};

#[derive(Debug, clap::Subcommand)]
pub enum Which {
    /// Grounding BEV mIoU per distance group.
    Grounding {
        predictions: PathBuf,
        /// The benchmark file, when predictions are `{id, prediction}` records.
        #[arg(long)]
        bench: Option<PathBuf>,
        /// A second predictions file scored the same way and shown beside
        /// (`saqa bench baseline`'s answers, blind or `--lidar`: the number to beat).
        #[arg(long)]
        baseline: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// Open-loop planning: L2, collision and intersection rates at 1/2/3 s.
    Planning {
        predictions: PathBuf,
        #[arg(long)]
        gt: PathBuf,
        /// The protocol the GT records must follow.
        #[arg(long, default_value = planning::Protocol::default().name(), value_parser = crate::named::<planning::Protocol>(&planning::Protocol::NAMES))]
        protocol: planning::Protocol,
        #[arg(long)]
        json: bool,
    },
    /// BLEU-1..4, ROUGE-L, CIDEr-D over `{id, prediction, references}` records.
    Language {
        predictions: PathBuf,
        /// Use the text as given (already tokenised) instead of saqa's PTB-like tokenizer.
        #[arg(long)]
        pretokenized: bool,
        #[arg(long)]
        json: bool,
    },
    /// A score per SA-QA task on `saqa generate` output with predictions.
    Qa {
        predictions: PathBuf,
        /// The generated qa.jsonl, when predictions are `{id, prediction}` records.
        #[arg(long)]
        qa: Option<PathBuf>,
        /// A second predictions file scored the same way and shown beside
        /// (`saqa bench baseline`'s answers, blind or `--lidar`: the number to beat).
        #[arg(long)]
        baseline: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
}

fn print_json(v: &impl Serialize) -> anyhow::Result<()> {
    println!("{}", serde_json::to_string_pretty(v)?);
    Ok(())
}

/// The benchmark's id and hash as the table's first line (for citing it).
fn print_benchmark(b: Option<&saqa::bench::manifest::BenchmarkId>) {
    if let Some(b) = b {
        println!("benchmark {} (sha256 {})\n", b.id, b.sha256);
    }
}

/// The report as JSON, with the baseline's report under `"baseline"` when given.
fn print_json_with_baseline<T: Serialize>(report: &T, baseline: Option<&T>) -> anyhow::Result<()> {
    let mut v = serde_json::to_value(report)?;
    if let (Some(b), Some(map)) = (baseline, v.as_object_mut()) {
        map.insert("baseline".to_string(), serde_json::to_value(b)?);
    }
    print_json(&v)
}

fn print_problems(problems: &[Problem]) {
    if problems.is_empty() {
        return;
    }
    eprintln!("{} input problems:", problems.len());
    for p in problems.iter().take(20) {
        eprintln!("  {p}");
    }
    if problems.len() > 20 {
        eprintln!(
            "  ... and {} more (all are in the --json output)",
            problems.len() - 20
        );
    }
}

pub fn run(which: Which) -> anyhow::Result<()> {
    match which {
        Which::Grounding {
            predictions,
            bench,
            baseline,
            json,
        } => {
            let r = grounding::evaluate(&predictions, bench.as_deref())?;
            if r.n == 0 {
                return nothing_to_score(
                    &r,
                    &r.problems,
                    json,
                    bench.as_deref().unwrap_or(&predictions),
                    "grounding benchmark records (with {id, prediction} answers give the benchmark \
                     as --bench)",
                );
            }
            // The baseline's answers are `{id, prediction}` records of the
            // same benchmark (the predictions file itself when it holds them).
            let b = baseline
                .as_deref()
                .map(|p| grounding::evaluate(p, Some(bench.as_deref().unwrap_or(&predictions))))
                .transpose()?;
            if let (Some(path), Some(b)) = (&baseline, &b) {
                check_baseline(path, b.n, b.n_missing, &b.problems, "--grounding")?;
            }
            if json {
                return print_json_with_baseline(&r, b.as_ref());
            }
            print_problems(&r.problems);
            print_benchmark(r.benchmark.as_ref());
            match &b {
                None => {
                    println!("| range (m) | count | mIoU |");
                    println!("|---|---|---|");
                    for (name, s) in &r.ranges {
                        println!("| {name} | {} | {} |", s.count, group_miou(s));
                    }
                    println!("| **all** | {} | **{:.4}** |", r.n, r.miou);
                }
                Some(b) => {
                    println!("| range (m) | count | mIoU | baseline mIoU |");
                    println!("|---|---|---|---|");
                    for (name, s) in &r.ranges {
                        let base = b.ranges.get(name).map_or("-".to_string(), group_miou);
                        println!("| {name} | {} | {} | {base} |", s.count, group_miou(s));
                    }
                    println!("| **all** | {} | **{:.4}** | {:.4} |", r.n, r.miou, b.miou);
                }
            }
            println!(
                "\nunparsed {} (partial {}, missing {}), class accuracy {:.2} %",
                r.n_unparsed,
                r.n_partial,
                r.n_missing,
                100.0 * r.class_accuracy
            );
            // The detection-style convention (precision at centre distances,
            // nuScenes' TP errors), beside the mIoU of the table above.
            println!(
                "\n| range (m) | count | P@0.5m | P@1m | P@2m | P@4m | matched@2m | mATE (m) | mASE | mAOE (rad) |"
            );
            println!("|---|---|---|---|---|---|---|---|---|---|");
            let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.4}"));
            let row = |name: &str, d: &grounding::DetectionScore| {
                // An empty group has no precision: "-", as its errors.
                let p = |t: &str| match d.precision.get(t) {
                    Some(v) if d.count > 0 => format!("{:.2} %", 100.0 * v),
                    _ => "-".to_string(),
                };
                println!(
                    "| {name} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                    d.count,
                    p("0.5"),
                    p("1"),
                    p("2"),
                    p("4"),
                    d.n_matched,
                    opt(d.trans_err),
                    opt(d.scale_err),
                    opt(d.orient_err)
                );
            };
            for (name, d) in &r.detection.ranges {
                row(&name.to_string(), d);
            }
            row("**all**", &r.detection.overall);
        }
        Which::Planning {
            predictions,
            gt,
            protocol,
            json,
        } => {
            let r = planning::evaluate(&predictions, &gt)?;
            planning::check_protocol(&r, &gt.display().to_string(), protocol)
                .map_err(anyhow::Error::msg)?;
            if json {
                print_json(&r)?;
                return nothing_scored(&r);
            }
            print_problems(&r.problems);
            print_benchmark(r.benchmark.as_ref());
            // Each row names its aggregation over the waypoints and the
            // published code that reports it that way.
            println!("| metric | 1s | 2s | 3s | Avg | aggregation (convention) |");
            println!("|---|---|---|---|---|---|");
            let row = |name: &str,
                       h: Option<&saqa::eval::horizons::Horizons>,
                       scale: f64,
                       how: &str| match h {
                Some(h) => println!(
                    "| {name} | {:.2} | {:.2} | {:.2} | {:.2} | {how} |",
                    scale * h.s1,
                    scale * h.s2,
                    scale * h.s3,
                    scale * h.avg
                ),
                None => println!("| {name} | - | - | - | - | {how} |"),
            };
            let (mean, at) = ("mean of the waypoints up to t", "the waypoint at t alone");
            row(
                "L2 (m)",
                r.l2.as_ref(),
                1.0,
                &format!("{mean} (OmniDrive, VAD `plan_L2`)"),
            );
            row(
                "L2 at t (m)",
                r.l2_at.as_ref(),
                1.0,
                &format!("{at} (VAD `plan_L2_stp3`)"),
            );
            row(
                "Collision (%)",
                r.collision.as_ref(),
                100.0,
                "any waypoint up to t (OmniDrive, BEV-Planner)",
            );
            row(
                "Collision mean (%)",
                r.collision_mean.as_ref(),
                100.0,
                &format!("{mean} (VAD `plan_obj_box_col`)"),
            );
            row(
                "Collision at t (%)",
                r.collision_at.as_ref(),
                100.0,
                &format!("{at} (VAD `plan_obj_box_col_stp3`)"),
            );
            row(
                "Intersection (%)",
                r.intersection.as_ref(),
                100.0,
                "any waypoint up to t (OmniDrive)",
            );
            row(
                "Intersection mean (%)",
                r.intersection_mean.as_ref(),
                100.0,
                mean,
            );
            row(
                "Intersection at t (%)",
                r.intersection_at.as_ref(),
                100.0,
                at,
            );
            // The end-to-end codes' own numbers, on their own 0.5 m grid.
            if let (Some(v), Some(u)) = (&r.vad, &r.uniad) {
                println!("\n| code's own metric (0.5 m grid) | 1s | 2s | 3s | Avg |");
                println!("|---|---|---|---|---|");
                let line = |name: &str, h: &saqa::eval::horizons::Horizons, scale: f64| {
                    println!(
                        "| {name} | {:.2} | {:.2} | {:.2} | {:.2} |",
                        scale * h.s1,
                        scale * h.s2,
                        scale * h.s3,
                        scale * h.avg
                    )
                };
                line("VAD `plan_L2` (m)", &v.plan_l2, 1.0);
                line("VAD `plan_L2_stp3` (m)", &v.plan_l2_stp3, 1.0);
                line("VAD `plan_obj_col` (%)", &v.plan_obj_col, 100.0);
                line("VAD `plan_obj_col_stp3` (%)", &v.plan_obj_col_stp3, 100.0);
                line("VAD `plan_obj_box_col` (%)", &v.plan_obj_box_col, 100.0);
                line(
                    "VAD `plan_obj_box_col_stp3` (%)",
                    &v.plan_obj_box_col_stp3,
                    100.0,
                );
                line("UniAD `L2` (m)", &u.l2, 1.0);
                line("UniAD `obj_col` (%)", &u.obj_col, 100.0);
                line("UniAD `obj_box_col` (%)", &u.obj_box_col, 100.0);
            }
            println!(
                "\n{} samples scored, {} unparsed, {} missing",
                r.n_valid, r.n_unparsed, r.n_missing
            );
            nothing_scored(&r)?;
        }
        Which::Language {
            predictions,
            pretokenized,
            json,
        } => {
            let r = language::evaluate(&predictions, pretokenized)?;
            if json {
                return print_json(&r);
            }
            print_problems(&r.problems);
            let s = &r.scores;
            println!(
                "| n | BLEU-1 | BLEU-2 | BLEU-3 | BLEU-4 | ROUGE-L | CIDEr (pycocoevalcap) | CIDEr x100 (DriveLM tables) |"
            );
            println!("|---|---|---|---|---|---|---|---|");
            println!(
                "| {} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.2} |",
                s.n, s.bleu_1, s.bleu_2, s.bleu_3, s.bleu_4, s.rouge_l, s.cider, s.cider_x100
            );
        }
        Which::Qa {
            predictions,
            qa: qa_file,
            baseline,
            json,
        } => {
            let r = qa::evaluate(&predictions, qa_file.as_deref())?;
            if r.n == 0 {
                return nothing_to_score(
                    &r,
                    &r.problems,
                    json,
                    qa_file.as_deref().unwrap_or(&predictions),
                    "QA records (a generated qa.jsonl; with {id, prediction} answers give it as --qa)",
                );
            }
            let b = baseline
                .as_deref()
                .map(|p| qa::evaluate(p, Some(qa_file.as_deref().unwrap_or(&predictions))))
                .transpose()?;
            if let (Some(path), Some(b)) = (&baseline, &b) {
                check_baseline(path, b.n, b.n_missing, &b.problems, "--qa")?;
            }
            if json {
                return print_json_with_baseline(&r, b.as_ref());
            }
            print_problems(&r.problems);
            print_benchmark(r.benchmark.as_ref());
            let scores = |s: &qa::TaskScore| {
                s.metrics
                    .iter()
                    .map(|(k, v)| format!("{k} {v:.4}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            match &b {
                None => {
                    println!("| task | n | unparsed | scores |");
                    println!("|---|---|---|---|");
                }
                Some(_) => {
                    println!("| task | n | unparsed | scores | baseline |");
                    println!("|---|---|---|---|---|");
                }
            }
            for (task, s) in &r.tasks {
                let base = b
                    .as_ref()
                    .map(|b| b.tasks.get(task).map_or_else(|| "-".to_string(), scores));
                println!(
                    "| {} | {} | {} | {} |{}",
                    task.code(),
                    s.n,
                    s.n_unparsed,
                    scores(s),
                    base.map_or(String::new(), |x| format!(" {x} |"))
                );
            }
            if r.n_missing > 0 {
                println!(
                    "\n{} records had no prediction (scored as unparsed)",
                    r.n_missing
                );
            }
        }
    }
    Ok(())
}

/// An evaluation of no record: its report (JSON) or its problems, then an
/// error, so that a script never reads an empty table as a score.
fn nothing_to_score(
    report: &impl Serialize,
    problems: &[Problem],
    json: bool,
    records: &std::path::Path,
    what: &str,
) -> anyhow::Result<()> {
    if json {
        print_json(report)?;
    } else {
        print_problems(problems);
    }
    anyhow::bail!("nothing to score: {} holds no {what}", records.display())
}

/// A distance group's mIoU in the table: `-` for a group without records.
fn group_miou(s: &grounding::RangeScore) -> String {
    if s.count == 0 {
        "-".to_string()
    } else {
        format!("{:.4}", s.miou)
    }
}

/// A baseline column is the baseline's score on the records evaluated, so
/// the baseline must answer every one of them, each on a usable line: one
/// made for another split or file (or cut short, or with lines lacking `id`
/// or `prediction`) would print a column of zeros that reads as a score.
fn check_baseline(
    path: &std::path::Path,
    n: usize,
    n_missing: usize,
    problems: &[Problem],
    records_flag: &str,
) -> anyhow::Result<()> {
    let file = path.display().to_string();
    let own: Vec<&Problem> = problems.iter().filter(|p| p.file == file).collect();
    if n_missing == 0 && own.is_empty() {
        return Ok(());
    }
    // A file read twice (the baseline as its own records file) lists a line twice.
    let lines: std::collections::BTreeSet<usize> = own.iter().map(|p| p.line).collect();
    let mut why = format!("baseline {file}: ");
    if let Some(first) = own.first() {
        why.push_str(&format!(
            "{} of its lines could not be used (first: line {}: {}), and ",
            lines.len(),
            first.line,
            first.message
        ));
    }
    why.push_str(&format!(
        "it has a line for {} of the {n} records evaluated ({n_missing} without one)",
        n - n_missing
    ));
    why.push_str(&format!(
        "; a baseline must answer every record of the same file: make it with `saqa bench \
         baseline {records_flag} FILE` from the file evaluated (was it made for another split?)"
    ));
    anyhow::bail!(why)
}

/// A planning evaluation that scored no sample has no L2 or collision rate;
/// it fails (after its report) so that a script never reads a perfect planner.
fn nothing_scored(r: &planning::PlanningReport) -> anyhow::Result<()> {
    if r.n_valid == 0 {
        anyhow::bail!(
            "no prediction could be scored ({} unparsed, {} missing): L2 and collision are undefined",
            r.n_unparsed,
            r.n_missing
        );
    }
    Ok(())
}

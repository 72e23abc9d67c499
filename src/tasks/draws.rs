//! How many pairs a run draws: task lists (`--tasks`), draws per task per
//! sample (`--per-sample`, `per_task`), and their checks, shared by every
//! front end.

use std::collections::BTreeMap;

use super::TaskId;

/// The most draws of one task on one sample (`per_sample`): more than any
/// keyframe has distinct choices (a nuScenes keyframe has at most a few
/// hundred annotations).
pub const MAX_PER_SAMPLE: usize = 1000;

/// Draws per task per sample unless asked otherwise.
pub const DEFAULT_PER_SAMPLE: usize = 1;

/// Check a number of draws per task per sample (`per_sample`, `--per-sample`).
pub fn check_per_sample(per_sample: usize) -> Result<(), String> {
    if (1..=MAX_PER_SAMPLE).contains(&per_sample) {
        Ok(())
    } else {
        Err(format!(
            "per_sample {per_sample}: expected 1 to {MAX_PER_SAMPLE} (no keyframe offers more \
             distinct draws; draws past a sample's choices are skipped as exhausted)"
        ))
    }
}

/// The tasks of a list of codes (`SP-01`, `sp01`, ...), in the list's order:
/// an unknown code, a task listed twice (the records would share ids) or an
/// empty list is an error. Every front end parses `--tasks` / `tasks=` here.
pub fn parse_task_list<S: AsRef<str>>(codes: &[S]) -> Result<Vec<TaskId>, String> {
    let tasks = codes
        .iter()
        .map(|code| {
            let code = code.as_ref();
            TaskId::from_code(code).ok_or_else(|| {
                let known: Vec<&str> = TaskId::ALL.iter().map(|t| t.code()).collect();
                format!(
                    "unknown task {code:?}: expected one of {}",
                    known.join(", ")
                )
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    check_task_list(&tasks)?;
    Ok(tasks)
}

/// Check per-task draw counts (`per_task`, `--per-sample TASK=N`): each one
/// within [`check_per_sample`]'s range, each of a task the run draws.
pub fn check_per_task(tasks: &[TaskId], per_task: &BTreeMap<TaskId, usize>) -> Result<(), String> {
    for (t, &n) in per_task {
        if !tasks.contains(t) {
            return Err(format!(
                "per_sample {t}={n}: the run does not draw {t} (add it to the tasks)"
            ));
        }
        check_per_sample(n).map_err(|e| format!("{t}: {e}"))?;
    }
    Ok(())
}

/// Draws per sample of task `t`: its own count in `per_task`, else `per_sample`.
pub fn draws_of(per_sample: usize, per_task: &BTreeMap<TaskId, usize>, t: TaskId) -> usize {
    per_task.get(&t).copied().unwrap_or(per_sample)
}

/// Read `--per-sample`: `N` (every task), `TASK=N,...` (those tasks; the
/// others 1), or both (`2,SP-02=5`): the count for every task (if given) and
/// each task's own.
pub fn parse_per_sample(text: &str) -> Result<(Option<usize>, BTreeMap<TaskId, usize>), String> {
    let mut all = None;
    let mut by_task = BTreeMap::new();
    for item in text.split(',').map(str::trim) {
        let number = |s: &str| {
            s.trim().parse::<usize>().map_err(|_| {
                format!("per_sample {item:?}: expected a whole number, or TASK=N (e.g. SP-02=3)")
            })
        };
        match item.split_once('=') {
            None => {
                if all.replace(number(item)?).is_some() {
                    return Err(format!("per_sample {text:?}: two counts for every task"));
                }
            }
            Some((code, n)) => {
                let t = parse_task_list(&[code.trim()])?[0];
                if by_task.insert(t, number(n)?).is_some() {
                    return Err(format!("per_sample {text:?}: {t} is given twice"));
                }
            }
        }
    }
    Ok((all, by_task))
}

/// Check a list of tasks built in code: not empty, no task twice.
pub fn check_task_list(tasks: &[TaskId]) -> Result<(), String> {
    if tasks.is_empty() {
        return Err("no tasks given: name at least one".to_string());
    }
    for (i, t) in tasks.iter().enumerate() {
        if tasks[..i].contains(t) {
            return Err(format!(
                "task {t} is listed twice (its records would share ids)"
            ));
        }
    }
    Ok(())
}

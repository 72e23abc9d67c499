//! Reading SP-01's Yes / No out of a free-form answer, by rules a reader can
//! check (the book's evaluation page lists them):
//!
//! - The text is split into clauses at `.`, `!`, `?`, `;`, `,` and the
//!   contrast words. A sentence ending in `?` is a question (an echo of the
//!   one asked) and says nothing.
//! - A clause says Yes or No by an answer word (`yes`, `yeah`, `correct`,
//!   `true` / `no`, `nope`, `incorrect`, `false`; `no` only as the first or
//!   last word of its clause, elsewhere it is a negation as in "no drivable
//!   area"), by a drivability word (`drivable`, `driveable`, `navigable`,
//!   `passable`, `reachable`, or `road` / `lane` / `roadway` / `street` right
//!   after `on`, `in`, `within`, `inside`, `onto`, `off`, `outside`), or by a
//!   bare affirmation (`It is.`, `It isn't.`).
//! - Negation flips a word's sense (`true`, `correct` and the drivability
//!   words; a bare `yes` or `no` is never negated): each `not` (and `n't`, `cannot`, `never`,
//!   `no`, `neither`, `nor`, `without`, `outside`, `off`, `beyond`, `non-`,
//!   `un-`) before it in its clause, so "outside the drivable area" is No and
//!   "not outside the drivable area" is Yes.
//! - Hedges ("not sure", "I don't know", "hard to say", "maybe") say nothing.
//! - After a contrast word (`but`, `however`, `actually`, `yet`), the
//!   clauses that follow it decide when they say anything; a clause introduced by
//!   `although`, `though`, `while` or `even if` is a concession and says
//!   nothing.
//! - The answer is what the deciding clauses say when they agree; when they
//!   contradict each other ("Yes, it is not drivable") or say nothing, it is
//!   unparsed.

/// Hedge phrases, removed before reading (their `not` negates nothing).
const HEDGES: [&str; 16] = [
    "not sure",
    "unsure",
    "not certain",
    "uncertain",
    "don't know",
    "do not know",
    "dont know",
    "can't tell",
    "cannot tell",
    "can not tell",
    "hard to say",
    "not clear",
    "unclear",
    "no idea",
    "maybe",
    "perhaps",
];

/// Answer words: (word, what it says, whether a negation flips it: "not
/// true" is No, a bare "yes" stays Yes). `no` is read apart (an answer only at
/// either end of its clause).
const ANSWER_WORDS: [(&str, bool, bool); 12] = [
    ("yes", true, false),
    ("yeah", true, false),
    ("yep", true, false),
    ("yup", true, false),
    ("affirmative", true, false),
    ("indeed", true, false),
    ("correct", true, true),
    ("true", true, true),
    ("nope", false, false),
    ("negative", false, false),
    ("incorrect", false, true),
    ("false", false, true),
];
const DRIVABLE: [&str; 6] = [
    "drivable",
    "driveable",
    "navigable",
    "passable",
    "reachable",
    "accessible",
];
const PLACES: [&str; 5] = ["road", "lane", "roadway", "street", "carriageway"];
const PLACE_PREPOSITIONS: [&str; 7] = ["on", "in", "within", "inside", "onto", "off", "outside"];
const NEGATORS: [&str; 9] = [
    "not", "never", "neither", "nor", "without", "outside", "off", "beyond", "no",
];
const CONTRASTS: [&str; 4] = ["but", "however", "actually", "yet"];
const CONCESSIONS: [&str; 3] = ["although", "though", "while"];
const SUBJECTS: [&str; 6] = ["it", "that", "this", "there", "point", "position"];
const AUXILIARIES: [&str; 8] = ["is", "does", "can", "could", "would", "will", "was", "be"];

/// The words of a text, lower case, with contractions and negative prefixes
/// spelled out (`isn't` -> `is not`, `cannot` -> `can not`, `non-drivable`
/// and `undrivable` -> `not drivable`, `off-road` -> `off road`).
fn words(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    for raw in text.split(|c: char| !(c.is_alphanumeric() || c == '\'' || c == '’' || c == '-')) {
        let w = raw.replace('’', "'");
        for part in w.split('-').filter(|p| !p.is_empty()) {
            let part = part.trim_matches('\'');
            if part.is_empty() {
                continue;
            }
            if part == "non" {
                out.push("not".to_string());
                continue;
            }
            if part == "cannot" {
                out.extend(["can".to_string(), "not".to_string()]);
                continue;
            }
            if let Some(base) = part.strip_suffix("n't") {
                let base = match base {
                    "wo" => "will",
                    "ca" => "can",
                    "sha" => "shall",
                    b => b,
                };
                out.extend([base.to_string(), "not".to_string()]);
                continue;
            }
            if let Some(rest) = part.strip_prefix("un")
                && DRIVABLE.contains(&rest)
            {
                out.extend(["not".to_string(), rest.to_string()]);
                continue;
            }
            if let Some(base) = part.strip_suffix("'s")
                && SUBJECTS.contains(&base)
            {
                out.extend([base.to_string(), "is".to_string()]);
                continue;
            }
            if part == "offroad" {
                out.extend(["off".to_string(), "road".to_string()]);
                continue;
            }
            out.push(part.to_string());
        }
    }
    out
}

/// What one clause says: Some(true) Yes, Some(false) No, None nothing;
/// Err(()) when it says both.
fn clause(words: &[String]) -> Result<Option<bool>, ()> {
    let w: Vec<&str> = words.iter().map(String::as_str).collect();
    let mut said: Option<bool> = None;
    let mut say = |v: bool| -> Result<(), ()> {
        match said {
            Some(s) if s != v => Err(()),
            _ => {
                said = Some(v);
                Ok(())
            }
        }
    };
    let last = w.len().saturating_sub(1);
    let mut negations = 0usize;
    for (i, &word) in w.iter().enumerate() {
        let flip = |v: bool| v ^ (negations % 2 == 1);
        if word == "no" && (i == 0 || i == last) {
            say(false)?;
        } else if let Some(&(_, says, negatable)) = ANSWER_WORDS.iter().find(|a| a.0 == word) {
            say(if negatable { flip(says) } else { says })?;
        } else if DRIVABLE.contains(&word)
            || (PLACES.contains(&word)
                && w[i.saturating_sub(3)..i]
                    .iter()
                    .any(|p| PLACE_PREPOSITIONS.contains(p)))
        {
            say(flip(true))?;
        }
        if NEGATORS.contains(&word) && !(word == "no" && (i == 0 || i == last)) {
            negations += 1;
        }
    }
    if said.is_none() {
        // A bare affirmation: "It is.", "It is not.", "Yes it can't."
        let core: Vec<&str> = w
            .iter()
            .copied()
            .filter(|x| !matches!(*x, "the" | "a" | "so" | "well" | "i" | "think" | "say"))
            .collect();
        let negated = core.iter().filter(|x| **x == "not").count();
        let rest: Vec<&str> = core.iter().copied().filter(|x| *x != "not").collect();
        if rest.len() == 2 && SUBJECTS.contains(&rest[0]) && AUXILIARIES.contains(&rest[1]) {
            said = Some(negated % 2 == 0);
        }
    }
    Ok(said)
}

/// `Yes` / `No` (SP-01) as the answer means it; `None` when it says neither
/// or both (unparsed). See the module documentation for the rules.
pub fn parse_yes_no(text: &str) -> Option<bool> {
    let mut lower = text.to_lowercase();
    for hedge in HEDGES {
        lower = lower.replace(hedge, " ");
    }
    // Sentences; a question says nothing.
    let mut clauses: Vec<(bool, Vec<String>)> = Vec::new(); // (after a contrast, words)
    let mut contrast_seen = false;
    let mut rest = lower.as_str();
    while !rest.is_empty() {
        let end = rest
            .find(['.', '!', '?', ';'])
            .map_or(rest.len(), |e| e + 1);
        let (sentence, tail) = rest.split_at(end);
        rest = tail;
        if sentence.ends_with('?') {
            continue;
        }
        for part in sentence.split(',') {
            let mut current: Vec<String> = Vec::new();
            let mut conceded = false;
            let mut flush = |current: &mut Vec<String>, conceded: bool, after: bool| {
                if !current.is_empty() && !conceded {
                    clauses.push((after, std::mem::take(current)));
                }
                current.clear();
            };
            for word in words(part) {
                if CONTRASTS.contains(&word.as_str()) {
                    flush(&mut current, conceded, contrast_seen);
                    conceded = false;
                    contrast_seen = true;
                    continue;
                }
                if CONCESSIONS.contains(&word.as_str()) {
                    flush(&mut current, conceded, contrast_seen);
                    conceded = true;
                    continue;
                }
                current.push(word);
            }
            flush(&mut current, conceded, contrast_seen);
        }
    }
    let mut said = Vec::new();
    for (after, c) in &clauses {
        match clause(c) {
            Ok(Some(v)) => said.push((*after, v)),
            Ok(None) => {}
            Err(()) => return None,
        }
    }
    // After a contrast word, the clauses that follow decide.
    let deciding: Vec<bool> = if said.iter().any(|(after, _)| *after) {
        said.iter().filter(|(a, _)| *a).map(|(_, v)| *v).collect()
    } else {
        said.iter().map(|(_, v)| *v).collect()
    };
    let first = *deciding.first()?;
    deciding.iter().all(|v| *v == first).then_some(first)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_and_negated_answers() {
        for (text, want) in [
            ("Yes.", Some(true)),
            ("No.", Some(false)),
            ("no, it is not", Some(false)),
            ("maybe", None),
            ("It is outside the drivable area.", Some(false)),
            ("It is not outside the drivable area.", Some(true)),
            ("Is it drivable? No.", Some(false)),
            ("Is it in a drivable area? Yes, it is.", Some(true)),
            ("I am not sure, but yes.", Some(true)),
            ("I am not sure.", None),
            ("Yes, it is not drivable.", None),
            ("No, the position is in a drivable area.", None),
            ("The point is on the road.", Some(true)),
            ("The point is off the road.", Some(false)),
            ("It is an off-road position.", Some(false)),
            ("It's non-drivable.", Some(false)),
            ("That location is undrivable.", Some(false)),
            ("There are no obstacles, so it is drivable.", Some(true)),
            ("It is not.", Some(false)),
            ("It's not.", Some(false)),
            ("It’s drivable.", Some(true)),
            ("That's right, it is.", Some(true)),
            ("It isn't in a drivable area.", Some(false)),
            (
                "The ego vehicle cannot drive there; it is not on a drivable lane.",
                Some(false),
            ),
            ("Although it looks drivable, it is not.", Some(false)),
            (
                "It looks drivable at first, but actually it is not.",
                Some(false),
            ),
            ("That is not true.", Some(false)),
            ("That is not correct, it is not drivable.", Some(false)),
            ("True", Some(true)),
            ("", None),
        ] {
            assert_eq!(parse_yes_no(text), want, "{text:?}");
        }
    }
}

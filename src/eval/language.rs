//! DriveLM language metrics, computed exactly as pycocoevalcap does on
//! pre-tokenised text: corpus BLEU-1..4 (`closest` reference length, its
//! `tiny`/`small` constants), ROUGE-L (beta 1.2, max precision and max recall
//! over the references, tokens split on single spaces), and CIDEr-D (n 4,
//! sigma 6, document frequencies from the evaluated set's references, the
//! clipped and length-penalised similarity, x10; "length" counts bigrams, as
//! pycocoevalcap's does).
//!
//! Raw text is tokenised first by [`tokenize`], a stand-in for the PTB
//! tokenizer pycocoevalcap runs through Java: lower-case, split off
//! punctuation, drop the punctuation tokens PTBTokenizer drops
//! (`. , ? ! : ; - -- ... ' '' ` `` ( ) [ ] { }`), join with single spaces.
//! With `pretokenized` the text is used as it is.

use std::collections::HashMap;

use serde::Serialize;

/// Language scores (raw fractions; CIDEr on its usual x10 scale).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LanguageScores {
    /// Items scored (records with a readable prediction and references).
    pub n: usize,
    /// Corpus BLEU-1 (unigram precision with the brevity penalty).
    pub bleu_1: f64,
    /// Corpus BLEU-2 (geometric mean of 1- and 2-gram precisions, with the brevity penalty).
    pub bleu_2: f64,
    /// Corpus BLEU-3 (geometric mean of 1- to 3-gram precisions, with the brevity penalty).
    pub bleu_3: f64,
    /// Corpus BLEU-4 (geometric mean of 1- to 4-gram precisions, with the brevity penalty).
    pub bleu_4: f64,
    /// Mean over items of ROUGE-L (beta 1.2, max precision and max recall over the references).
    pub rouge_l: f64,
    /// Mean over items of CIDEr-D (n 4, sigma 6, idf from the references),
    /// on the x10 scale, as pycocoevalcap returns it.
    pub cider: f64,
    /// `cider` x 100, the scale DriveLM-style tables print.
    pub cider_x100: f64,
    /// Per-item CIDEr-D, in input order.
    #[serde(skip)]
    pub cider_per_item: Vec<f64>,
}

const DROPPED: [&str; 18] = [
    ".", ",", "?", "!", ":", ";", "-", "--", "...", "'", "''", "`", "``", "(", ")", "[", "]", "{",
];

/// PTB-like tokenisation for raw text (see the module docs).
pub fn tokenize(text: &str) -> String {
    let lower = text.to_lowercase();
    let mut tokens: Vec<String> = Vec::new();
    let mut cur = String::new();
    let flush = |cur: &mut String, tokens: &mut Vec<String>| {
        if !cur.is_empty() {
            tokens.push(std::mem::take(cur));
        }
    };
    let chars: Vec<char> = lower.chars().collect();
    for (i, &c) in chars.iter().enumerate() {
        let keep_inside = (c == '.' || c == ',') // decimals and thousands: 3.5, 1,000
            && i > 0
            && chars[i - 1].is_ascii_digit()
            && chars.get(i + 1).is_some_and(|n| n.is_ascii_digit());
        if c.is_whitespace() {
            flush(&mut cur, &mut tokens);
        } else if c.is_alphanumeric()
            || c == '_'
            || keep_inside
            || (c == '\'' && !cur.is_empty() && chars.get(i + 1).is_some_and(|n| n.is_alphabetic()))
        {
            cur.push(c);
        } else {
            flush(&mut cur, &mut tokens);
            tokens.push(c.to_string());
        }
    }
    flush(&mut cur, &mut tokens);
    tokens.retain(|t| !DROPPED.contains(&t.as_str()) && t != "}");
    tokens.join(" ")
}

/// n-gram counts; an n-gram is a slice of its text's words (no copies, so
/// memory stays near-linear in the input; ordered as the words' text).
type Counts<'a> = HashMap<&'a [&'a str], usize>;

/// CIDEr's per-order tf-idf vectors, their norms, and the "length".
type TfIdf<'a> = (Vec<HashMap<&'a [&'a str], f64>>, [f64; 4], usize);

fn ngrams<'a>(words: &'a [&'a str], n: usize) -> Counts<'a> {
    let mut c = Counts::new();
    for k in 1..=n {
        for w in words.windows(k) {
            *c.entry(w).or_default() += 1;
        }
    }
    c
}

fn split_ws(s: &str) -> Vec<&str> {
    s.split_whitespace().collect()
}

/// pycocoevalcap BLEU-1..4 over the corpus.
pub fn bleu(hyps: &[String], refs: &[Vec<String>]) -> [f64; 4] {
    const N: usize = 4;
    let (tiny, small) = (1e-15, 1e-9);
    let mut guess = [0usize; N];
    let mut correct = [0usize; N];
    let (mut testlen_total, mut reflen_total) = (0usize, 0usize);
    for (hyp, rs) in hyps.iter().zip(refs) {
        let words = split_ws(hyp);
        let testlen = words.len();
        let ref_words: Vec<Vec<&str>> = rs.iter().map(|r| split_ws(r)).collect();
        let mut maxcounts: Counts = Counts::new();
        let mut reflens = Vec::new();
        for rw in &ref_words {
            reflens.push(rw.len());
            for (g, c) in ngrams(rw, N) {
                let e = maxcounts.entry(g).or_default();
                *e = (*e).max(c);
            }
        }
        // "closest": the reference length nearest the hypothesis length, the shorter on ties.
        let reflen = reflens
            .iter()
            .map(|&l| ((l as i64 - testlen as i64).abs(), l))
            .min()
            .map_or(0, |x| x.1);
        testlen_total += testlen;
        reflen_total += reflen;
        for (k, g) in guess.iter_mut().enumerate() {
            *g += (testlen + 1).saturating_sub(k + 1);
        }
        for (g, c) in ngrams(&words, N) {
            correct[g.len() - 1] += c.min(maxcounts.get(g).copied().unwrap_or(0));
        }
    }
    let mut out = [0.0; N];
    let mut b = 1.0f64;
    for k in 0..N {
        b *= (correct[k] as f64 + tiny) / (guess[k] as f64 + small);
        out[k] = b.powf(1.0 / (k as f64 + 1.0));
    }
    let ratio = (testlen_total as f64 + tiny) / (reflen_total as f64 + small);
    if ratio < 1.0 {
        for o in &mut out {
            *o *= (1.0 - 1.0 / ratio).exp();
        }
    }
    out
}

fn lcs(a: &[&str], b: &[&str]) -> usize {
    let (long, short) = if a.len() < b.len() { (b, a) } else { (a, b) };
    let mut prev = vec![0usize; short.len() + 1];
    let mut cur = vec![0usize; short.len() + 1];
    for x in long {
        for (j, y) in short.iter().enumerate() {
            cur[j + 1] = if x == y {
                prev[j] + 1
            } else {
                prev[j + 1].max(cur[j])
            };
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[short.len()]
}

/// pycocoevalcap ROUGE-L of one hypothesis.
pub fn rouge_l(hyp: &str, refs: &[String]) -> f64 {
    let beta: f64 = 1.2;
    let c: Vec<&str> = hyp.split(' ').collect();
    let (mut pmax, mut rmax) = (0.0f64, 0.0f64);
    for r in refs {
        let t: Vec<&str> = r.split(' ').collect();
        let l = lcs(&t, &c) as f64;
        pmax = pmax.max(l / c.len() as f64);
        rmax = rmax.max(l / t.len() as f64);
    }
    if pmax != 0.0 && rmax != 0.0 {
        ((1.0 + beta * beta) * pmax * rmax) / (rmax + beta * beta * pmax)
    } else {
        0.0
    }
}

/// pycocoevalcap CIDEr-D per item.
pub fn cider(hyps: &[String], refs: &[Vec<String>]) -> Vec<f64> {
    const N: usize = 4;
    let sigma: f64 = 6.0;
    let ref_words: Vec<Vec<Vec<&str>>> = refs
        .iter()
        .map(|rs| rs.iter().map(|r| split_ws(r)).collect())
        .collect();
    let hyp_words: Vec<Vec<&str>> = hyps.iter().map(|h| split_ws(h)).collect();
    let crefs: Vec<Vec<Counts>> = ref_words
        .iter()
        .map(|rs| rs.iter().map(|w| ngrams(w, N)).collect())
        .collect();
    let ctest: Vec<Counts> = hyp_words.iter().map(|w| ngrams(w, N)).collect();
    let mut df: HashMap<&[&str], f64> = HashMap::new();
    for rs in &crefs {
        let mut seen: Vec<&[&str]> = rs.iter().flat_map(|r| r.keys().copied()).collect();
        seen.sort();
        seen.dedup();
        for g in seen {
            *df.entry(g).or_default() += 1.0;
        }
    }
    let ref_len = (crefs.len() as f64).ln();
    fn tf_idf<'a>(cnts: &Counts<'a>, df: &HashMap<&[&str], f64>, ref_len: f64) -> TfIdf<'a> {
        const N: usize = 4;
        let mut vec: Vec<HashMap<&'a [&'a str], f64>> = vec![HashMap::new(); N];
        let mut norm = [0.0f64; N];
        let mut length = 0usize;
        // Sorted so the float sums run in one fixed order.
        let mut items: Vec<(&'a [&'a str], &usize)> = cnts.iter().map(|(g, c)| (*g, c)).collect();
        items.sort();
        for (g, tf) in items {
            let d = df.get(g).copied().unwrap_or(0.0).max(1.0).ln();
            let n = g.len() - 1;
            let v = *tf as f64 * (ref_len - d);
            vec[n].insert(g, v);
            norm[n] += v * v;
            if n == 1 {
                length += tf;
            }
        }
        (vec, norm.map(f64::sqrt), length)
    }
    let vec_of = |cnts| tf_idf(cnts, &df, ref_len);
    let mut scores = Vec::with_capacity(hyps.len());
    for (test, rs) in ctest.iter().zip(&crefs) {
        let (vh, nh, lh) = vec_of(test);
        let mut score = [0.0f64; N];
        for r in rs {
            let (vr, nr, lr) = vec_of(r);
            let delta = lh as f64 - lr as f64;
            for n in 0..N {
                let mut val = 0.0;
                let mut keys: Vec<_> = vh[n].iter().collect();
                keys.sort_by(|a, b| a.0.cmp(b.0));
                for (g, h) in keys {
                    let rv = vr[n].get(g).copied().unwrap_or(0.0);
                    val += h.min(rv) * rv;
                }
                if nh[n] != 0.0 && nr[n] != 0.0 {
                    val /= nh[n] * nr[n];
                }
                val *= std::f64::consts::E.powf(-(delta * delta) / (2.0 * sigma * sigma));
                score[n] += val;
            }
        }
        let avg = score.iter().sum::<f64>() / N as f64 / rs.len().max(1) as f64 * 10.0;
        scores.push(avg);
    }
    scores
}

/// All scores over (hypothesis, references) items.
pub fn score(hyps: &[String], refs: &[Vec<String>]) -> LanguageScores {
    if hyps.is_empty() {
        return LanguageScores::default();
    }
    let [b1, b2, b3, b4] = bleu(hyps, refs);
    let rouge: Vec<f64> = hyps.iter().zip(refs).map(|(h, r)| rouge_l(h, r)).collect();
    let cider_per_item = cider(hyps, refs);
    LanguageScores {
        n: hyps.len(),
        bleu_1: b1,
        bleu_2: b2,
        bleu_3: b3,
        bleu_4: b4,
        rouge_l: rouge.iter().sum::<f64>() / rouge.len() as f64,
        cider: cider_per_item.iter().sum::<f64>() / cider_per_item.len() as f64,
        cider_x100: 100.0 * cider_per_item.iter().sum::<f64>() / cider_per_item.len() as f64,
        cider_per_item,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(v: &[&str]) -> Vec<String> {
        v.iter().map(|x| x.to_string()).collect()
    }

    #[test]
    fn spec_fixed_values() {
        let refs = vec![
            s(&["go straight", "keep going straight"]),
            s(&["turn left at the intersection"]),
            s(&["slow down and stop"]),
        ];
        let hyps = s(&[
            "go straight",
            "turn right at the intersection",
            "slow down and stop",
        ]);
        let r = score(&hyps, &refs);
        assert!((r.cider - 5.695535).abs() < 5e-7, "{}", r.cider);
        // The x100 scale of DriveLM-style tables, from the same number.
        assert!((r.cider_x100 - 569.5535).abs() < 5e-5, "{}", r.cider_x100);
        for (got, want) in r.cider_per_item.iter().zip([3.003272, 4.083333, 10.0]) {
            assert!((got - want).abs() < 5e-7, "{:?}", r.cider_per_item);
        }
        assert!((r.rouge_l - 0.933333).abs() < 5e-7, "{}", r.rouge_l);
        assert!((r.bleu_4 - 0.607680).abs() < 5e-7, "{}", r.bleu_4);
    }

    #[test]
    fn tokenizer() {
        assert_eq!(
            tokenize("Go straight, then TURN left."),
            "go straight then turn left"
        );
        assert_eq!(
            tokenize("Keep 3.5 m (about 1,000 cm)!"),
            "keep 3.5 m about 1,000 cm"
        );
        assert_eq!(tokenize("It's the ego's lane"), "it's the ego's lane");
    }
}

/// A language evaluation of a predictions file.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LanguageReport {
    /// The scores over the records that could be read.
    #[serde(flatten)]
    pub scores: LanguageScores,
    /// Lines and records that could not be scored, and why.
    pub problems: Vec<super::input::Problem>,
}

/// Score `{id, prediction, references: [...]}` records; raw text is
/// tokenised with [`tokenize`] unless `pretokenized`.
pub fn evaluate(
    path: &std::path::Path,
    pretokenized: bool,
) -> Result<LanguageReport, super::input::InputError> {
    let lines = super::input::read_jsonl(path)?;
    Ok(evaluate_lines(&lines, pretokenized))
}

/// [`evaluate`] on records already read (from a file or given in memory).
pub fn evaluate_lines(lines: &super::input::JsonLines, pretokenized: bool) -> LanguageReport {
    use super::input::{Reference, join_predictions, kind, str_field};
    let mut problems = lines.problems.clone();
    let prep = |s: &str| {
        if pretokenized {
            s.to_string()
        } else {
            tokenize(s)
        }
    };
    let joined = join_predictions(
        lines,
        "id",
        Reference::Own,
        |m| {
            let pred = str_field(m, "prediction")?;
            let refs = match m.get("references") {
                Some(serde_json::Value::Array(a))
                    if !a.is_empty() && a.iter().all(serde_json::Value::is_string) =>
                {
                    a.iter().filter_map(|v| v.as_str()).map(prep).collect()
                }
                Some(serde_json::Value::Array(a)) if a.is_empty() => {
                    return Err("`references` is empty".into());
                }
                Some(other) => {
                    return Err(format!(
                        "`references` must be a list of strings, found {}",
                        kind(other)
                    ));
                }
                None => return Err("missing field `references`".into()),
            };
            Ok((prep(pred), refs))
        },
        &mut problems,
    );
    let (hyps, refs): (Vec<String>, Vec<Vec<String>>) = joined
        .predictions
        .into_iter()
        .filter_map(|(_, p)| p.value)
        .unzip();
    LanguageReport {
        scores: score(&hyps, &refs),
        problems,
    }
}

//! The `answers` target of the fuzzer: correct answers in the phrasings a
//! model may use, built from real records of the example data, must score as
//! correct. SP-01's Yes / No in paraphrases (negations, a question echoed, a
//! hedge before the answer), SR-03's distance with units and object numbers
//! around it, and SP-02's object sentence with sizes in centimetres and the
//! angle in radians; each in random case, with or without a final stop and an
//! "Answer:" lead. A paraphrase read otherwise than the template's answer is
//! a finding.

use saqa::eval::parse::{parse_distance, parse_object, parse_yes_no};
use saqa::generate::QaRecord;
use saqa::tasks::TaskId;

use super::Rng;

const YES: [&str; 16] = [
    "Yes.",
    "It's on the road, so yes.",
    "yes, it is.",
    "Yes, it is in a drivable area.",
    "Yes, the position ({x}, {y}) is drivable.",
    "It is drivable.",
    "The point is on a drivable lane.",
    "It is in the drivable area.",
    "Is it in a drivable area? Yes.",
    "I am not sure, but yes.",
    "It is not outside the drivable area.",
    "The location is on the road.",
    "True.",
    "Correct, it is drivable.",
    "Although it is near the curb, it is drivable.",
    "The ego vehicle could drive there: it is a drivable position.",
];

const NO: [&str; 16] = [
    "No.",
    "It's not drivable.",
    "no, it is not.",
    "No, it is not in a drivable area.",
    "It is not drivable.",
    "It is outside the drivable area.",
    "The point is off the road.",
    "It isn't on a drivable lane.",
    "Is it drivable? No.",
    "I am not sure, but no.",
    "The position ({x}, {y}) is non-drivable.",
    "The ego vehicle cannot drive there; it is not in a drivable area.",
    "False.",
    "That is not correct, it is not drivable.",
    "It looks drivable, but actually it is not.",
    "There is no drivable area at ({x}, {y}).",
];

const DISTANCE: [&str; 12] = [
    "{d}",
    "{d} m",
    "{d}m",
    "{d} meters",
    "about {d} metres",
    "The distance is {d} m.",
    "Object 1 and object 2 are {d} m apart.",
    "The 2 objects are {d} meters apart.",
    "{cm} cm",
    "{km} km",
    "They are {d} m ({cm} cm) apart.",
    "The 1st and the 2nd object are {d} metres apart.",
];

/// A paraphrase dressed the way answers come: case, final stop, a lead.
fn dress(rng: &mut Rng, text: &str) -> String {
    let mut s = match rng.n(4) {
        0 => text.to_uppercase(),
        1 => text.to_lowercase(),
        _ => text.to_string(),
    };
    if rng.n(3) == 0 {
        s = s.trim_end_matches('.').to_string();
    }
    if rng.n(4) == 0 {
        s = format!("Answer: {s}");
    }
    s
}

/// One execution: a record and a phrasing of its answer; `Err` names a
/// paraphrase read wrong.
pub fn check(rng: &mut Rng, records: &[QaRecord]) -> Result<(), String> {
    let r = &records[rng.n(records.len())];
    let wrong =
        |text: &str, got: String| Err(format!("{} {:?}: {text:?} read as {got}", r.task, r.answer));
    match r.task {
        TaskId::Sp01 => {
            let yes = r.answer.trim() == "Yes";
            let forms = if yes { &YES } else { &NO };
            let (x, y) = (rng.n(20) as f64 - 2.5, rng.n(10) as f64 - 5.0);
            let form = forms[rng.n(forms.len())]
                .replace("{x}", &format!("{x:+.1}"))
                .replace("{y}", &format!("{y:+.1}"));
            let text = dress(rng, &form);
            match parse_yes_no(&text) {
                Some(v) if v == yes => Ok(()),
                got => wrong(&text, format!("{got:?}")),
            }
        }
        TaskId::Sr03 => {
            let d: f64 = r
                .answer
                .trim()
                .parse()
                .map_err(|_| format!("SR-03 answer {:?} is not a number", r.answer))?;
            let form = DISTANCE[rng.n(DISTANCE.len())];
            let text = dress(
                rng,
                &form
                    .replace("{d}", r.answer.trim())
                    .replace("{cm}", &format!("{}", d * 100.0))
                    .replace("{km}", &format!("{}", d / 1000.0)),
            );
            match parse_distance(&text) {
                Some(v) if (v - d).abs() <= 1e-9 * d.abs().max(1.0) => Ok(()),
                got => wrong(&text, format!("{got:?}")),
            }
        }
        TaskId::Sp02 => {
            let base = parse_object(&r.answer)
                .ok_or_else(|| format!("template answer {:?} unparsed", r.answer))?;
            let h = base.height.unwrap_or(0.0);
            let mut text = r.answer.clone();
            let sizes = rng.n(2) == 0;
            if sizes {
                for (key, v) in [
                    ("length", base.length),
                    ("width", base.width),
                    ("height", h),
                ] {
                    text = replace_value(&text, key, &format!("{} cm", v * 100.0));
                }
            }
            let radians = rng.n(3);
            if radians == 1 {
                text = replace_value(
                    &text,
                    "angles in degree",
                    &format!("{} rad", base.yaw_deg.to_radians()),
                );
            } else if radians == 2 {
                text = replace_value(
                    &text,
                    "angles in degree",
                    &format!("{}", base.yaw_deg.to_radians()),
                );
                text = text.replace("angles in degree", "angles in radians");
            }
            let text = dress(rng, &text);
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs().max(1.0);
            match parse_object(&text) {
                Some(p)
                    if p.class == base.class
                        && close(p.x, base.x)
                        && close(p.y, base.y)
                        && close(p.length, base.length)
                        && close(p.width, base.width)
                        && close(p.height.unwrap_or(0.0), h)
                        && close(p.yaw_deg, base.yaw_deg) =>
                {
                    Ok(())
                }
                got => wrong(&text, format!("{got:?}")),
            }
        }
        _ => Ok(()),
    }
}

/// `text` with the number after `key: ` replaced by `value`.
fn replace_value(text: &str, key: &str, value: &str) -> String {
    let Some(at) = text.find(&format!("{key}: ")) else {
        return text.to_string();
    };
    let start = at + key.len() + 2;
    let end = start
        + text[start..]
            .find(|c: char| !(c.is_ascii_digit() || "+-.e".contains(c)))
            .unwrap_or(text.len() - start);
    // A trailing "." ending the sentence is not part of the number.
    let end = if text[start..end].ends_with('.') {
        end - 1
    } else {
        end
    };
    format!("{}{value}{}", &text[..start], &text[end..])
}

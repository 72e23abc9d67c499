//! Reading numbers back out of model answers, tolerant of case, spacing,
//! signs and phrasing, and never panicking on any input.
//!
//! The object sentence (SP-02 and the grounding benchmark, `docs/src/conventions.md`):
//! `The object is a <class> [in the <camera> | in the <direction>, <heading>,]
//! [,] location: (x, y), length: l, width: w, height: h, angles in degree(s):
//! yaw[, velocity ...].` A **full** parse has the class and all six numbers; a
//! **partial** parse still has the location, length, width and angle (class
//! or height missing); anything else is unparsed.

use crate::scene::DetectionClass;

/// One object read from an answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParsedObject {
    /// The last detection class named before the location; `None` when none is recognised.
    pub class: Option<DetectionClass>,
    /// Location x (forward, ego frame), metres, as written.
    pub x: f64,
    /// Location y (left, ego frame), metres, as written.
    pub y: f64,
    /// Length, metres.
    pub length: f64,
    /// Width, metres.
    pub width: f64,
    /// Height, metres; `None` when the answer gives none (a partial parse).
    pub height: Option<f64>,
    /// Heading in degrees, counter-clockwise from the ego's +x axis, as written.
    pub yaw_deg: f64,
}

impl ParsedObject {
    /// Whether this is a full parse: both the class and the height were read.
    pub fn is_full(&self) -> bool {
        self.class.is_some() && self.height.is_some()
    }

    /// Its BEV box, to compare with a GT box.
    pub fn bev_box(&self) -> crate::geometry::BevBox {
        crate::geometry::BevBox {
            x: self.x,
            y: self.y,
            length: self.length,
            width: self.width,
            yaw_rad: self.yaw_deg.to_radians(),
        }
    }
}

/// A number at the start of `s` (after spaces): `[+-]digits[.digits][e[+-]digits]`,
/// finite. Returns the value and the rest.
fn number(s: &str) -> Option<(f64, &str)> {
    let s = s.trim_start();
    let b = s.as_bytes();
    let mut i = 0;
    if i < b.len() && (b[i] == b'+' || b[i] == b'-') {
        i += 1;
    }
    let digits_start = i;
    while i < b.len() && b[i].is_ascii_digit() {
        i += 1;
    }
    let mut has_digits = i > digits_start;
    if i < b.len() && b[i] == b'.' {
        i += 1;
        let frac = i;
        while i < b.len() && b[i].is_ascii_digit() {
            i += 1;
        }
        has_digits |= i > frac;
    }
    if !has_digits {
        return None;
    }
    if i < b.len() && (b[i] == b'e' || b[i] == b'E') {
        let mut j = i + 1;
        if j < b.len() && (b[j] == b'+' || b[j] == b'-') {
            j += 1;
        }
        let exp = j;
        while j < b.len() && b[j].is_ascii_digit() {
            j += 1;
        }
        if j > exp {
            i = j;
        }
    }
    let v: f64 = s[..i].parse().ok()?;
    v.is_finite().then_some((v, &s[i..]))
}

/// `(x, y)` at the start of `s` (after spaces).
fn pair(s: &str) -> Option<([f64; 2], &str)> {
    let s = s.trim_start().strip_prefix('(')?;
    let (x, s) = number(s)?;
    let s = s.trim_start().strip_prefix(',')?;
    let (y, s) = number(s)?;
    let s = s.trim_start().strip_prefix(')')?;
    Some(([x, y], s))
}

/// The value of `key: <number>` in `s` (first occurrence of the key that is
/// followed by a colon and a number).
fn keyed(s: &str, keys: &[&str]) -> Option<f64> {
    for key in keys {
        let mut from = 0;
        while let Some(pos) = s[from..].find(key) {
            let after = &s[from + pos + key.len()..];
            if let Some(rest) = after.trim_start().strip_prefix(':')
                && let Some((v, _)) = number(rest)
            {
                return Some(v);
            }
            from += pos + key.len();
        }
    }
    None
}

/// Class names as they may appear (lower case): `traffic_cone`, `traffic cone`.
fn class_at_end(s: &str) -> Option<DetectionClass> {
    // The last class name mentioned in `s` wins (the one right before the location).
    let mut best: Option<(usize, DetectionClass)> = None;
    for c in DetectionClass::ALL {
        let name = c.name();
        for variant in [name.to_string(), name.replace('_', " ")] {
            if let Some(pos) = rfind_word(s, &variant)
                && best.is_none_or(|(p, _)| pos > p)
            {
                best = Some((pos, c));
            }
        }
    }
    best.map(|(_, c)| c)
}

/// Last position of `word` in `s` not inside a longer word.
fn rfind_word(s: &str, word: &str) -> Option<usize> {
    let mut end = s.len();
    while let Some(pos) = s[..end].rfind(word) {
        let before = s[..pos].chars().next_back();
        let after = s[pos + word.len()..].chars().next();
        let boundary = |c: Option<char>| c.is_none_or(|c| !c.is_ascii_alphanumeric() && c != '_');
        if boundary(before) && boundary(after) {
            return Some(pos);
        }
        end = pos;
    }
    None
}

/// The largest coordinate or size (metres) an answer may give; more is unparsed.
pub const MAX_METRES: f64 = 1e5;

/// Every object described in `text`, in order: each starts at a
/// `location: (x, y)`; its class is the last class named between the previous
/// location and this one; its sizes and angle are read up to the next location.
pub fn parse_objects(text: &str) -> Vec<ParsedObject> {
    let lower = text.to_ascii_lowercase();
    let s = lower.as_str();
    // Positions of `location` followed by `:` and a pair.
    let mut locs: Vec<(usize, [f64; 2], usize)> = Vec::new();
    let mut from = 0;
    while let Some(pos) = s[from..].find("location") {
        let start = from + pos;
        let after = &s[start + "location".len()..];
        if let Some(rest) = after.trim_start().strip_prefix(':')
            && let Some((xy, rest2)) = pair(rest)
        {
            let end = s.len() - rest2.len();
            locs.push((start, xy, end));
        }
        from = start + "location".len();
    }
    let mut out = Vec::new();
    let mut prev_end = 0;
    for (i, (start, xy, end)) in locs.iter().enumerate() {
        let next = locs.get(i + 1).map_or(s.len(), |l| l.0);
        let fields = &s[*end..next];
        let class = class_at_end(&s[prev_end..*start]);
        let length = keyed(fields, &["length"]);
        let width = keyed(fields, &["width"]);
        let height = keyed(fields, &["height"]);
        let yaw = keyed(
            fields,
            &[
                "angles in degrees",
                "angles in degree",
                "angle in degrees",
                "angle in degree",
                "angles",
                "angle",
                "yaw",
            ],
        );
        // Positions and sizes beyond MAX_METRES cannot be a driving scene's,
        // and overflow areas into inf / NaN IoUs: such an object is unparsed.
        let sane = |v: f64| v.abs() <= MAX_METRES;
        if let (Some(length), Some(width), Some(yaw_deg)) = (length, width, yaw)
            && [xy[0], xy[1], length, width, height.unwrap_or(0.0)]
                .into_iter()
                .all(sane)
            && yaw_deg.abs() <= MAX_METRES
        {
            out.push(ParsedObject {
                class,
                x: xy[0],
                y: xy[1],
                length,
                width,
                height,
                yaw_deg,
            });
        }
        // The next object's class is named after this object's location.
        prev_end = *end;
    }
    out
}

/// The object of an SP-02 / grounding answer (the first one described).
pub fn parse_object(text: &str) -> Option<ParsedObject> {
    parse_objects(text).into_iter().next()
}

/// `Yes` / `No` (SP-01): the answer's first yes/no word.
pub fn parse_yes_no(text: &str) -> Option<bool> {
    let lower = text.to_ascii_lowercase();
    for word in lower.split(|c: char| !c.is_ascii_alphabetic()) {
        match word {
            "yes" | "true" | "drivable" => return Some(true),
            "no" | "not" | "false" => return Some(false),
            _ => {}
        }
    }
    None
}

/// The first `(x, y)` in the answer (SR-04).
pub fn parse_point(text: &str) -> Option<[f64; 2]> {
    let mut from = 0;
    while let Some(pos) = text[from..].find('(') {
        if let Some((xy, _)) = pair(&text[from + pos..]) {
            return Some(xy);
        }
        from += pos + 1;
    }
    None
}

/// The first number in the answer (SR-03's distance).
pub fn parse_number(text: &str) -> Option<f64> {
    let b = text.as_bytes();
    for i in 0..b.len() {
        let starts = b[i].is_ascii_digit()
            || ((b[i] == b'+' || b[i] == b'-' || b[i] == b'.') && i + 1 < b.len());
        let after_word = i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'.');
        if starts
            && after_word
            && text.is_char_boundary(i)
            && let Some((v, _)) = number(&text[i..])
        {
            return Some(v);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn appendix_b_checks() {
        let p = parse_object(
            "The object is a car in the front left, same direction as you, location: (+12.3, +4.5), length: 4.5, \
             width: 1.9, height: 1.6, angles in degrees: -3.2.",
        )
        .unwrap();
        assert_eq!(p.class, Some(DetectionClass::Car));
        assert_eq!(
            (p.x, p.y, p.length, p.width, p.height, p.yaw_deg),
            (12.3, 4.5, 4.5, 1.9, Some(1.6), -3.2)
        );
        assert!(p.is_full());
        assert_eq!(parse_object("I think it is a car at (+3.0, +1.0)."), None);
    }

    #[test]
    fn tolerant_forms() {
        let p = parse_object(
            "the object is an TRAFFIC CONE in the CAM_FRONT location:(12, -4.5),length:0.4,width: 0.4 ,height :0.8, \
             angles in degree: 7, velocity: (0.0, 0.0)",
        )
        .unwrap();
        assert_eq!(p.class, Some(DetectionClass::TrafficCone));
        assert_eq!((p.x, p.y, p.yaw_deg), (12.0, -4.5, 7.0));
        // Partial: no class, no height.
        let p = parse_object("location: (1.0, 2.0), length: 4, width: 2, angle: 90").unwrap();
        assert!(!p.is_full() && p.class.is_none() && p.height.is_none());
        assert_eq!(
            parse_object("location: (1.0, 2.0), length: 4, height: 2, angle: 90"),
            None
        );
        assert_eq!(
            parse_object("location: (nan, 2.0), length: 4, width: 2, angle: 90"),
            None
        );
    }

    #[test]
    fn lists_and_scalars() {
        let objs = parse_objects(
            "There are 2 objects on the lane: a car, location: (+1.0, -2.0), length: 4.6, width: 1.9, height: 1.6, \
             angles in degree: +0.5; a truck, location: (+20.0, -2.0), length: 7.5, width: 2.5, height: 3.2, angles in degree: 0.0.",
        );
        assert_eq!(objs.len(), 2);
        assert_eq!(objs[0].class, Some(DetectionClass::Car));
        assert_eq!(objs[1].class, Some(DetectionClass::Truck));
        assert_eq!(objs[1].x, 20.0);
        assert_eq!(parse_yes_no("Yes."), Some(true));
        assert_eq!(parse_yes_no("no, it is not"), Some(false));
        assert_eq!(parse_yes_no("maybe"), None);
        assert_eq!(
            parse_point("It will be at (+8.9, -8.8)."),
            Some([8.9, -8.8])
        );
        assert_eq!(parse_number("17.9"), Some(17.9));
        assert_eq!(parse_number("about 12 meters"), Some(12.0));
        assert_eq!(parse_number("CAM2 is 3.5 m"), Some(3.5));
    }

    #[test]
    fn never_panics_on_noise() {
        // A deterministic byte soup: every prefix of it, through every parser.
        let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
        let alphabet: Vec<char> =
            "location:(),.+-0123456789e length width height angles in degree yaw a car é€\u{0}\n"
                .chars()
                .collect();
        for _ in 0..3000 {
            let mut s = String::new();
            for _ in 0..(x % 120) {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                s.push(alphabet[(x % alphabet.len() as u64) as usize]);
            }
            let _ = parse_objects(&s);
            let _ = parse_yes_no(&s);
            let _ = parse_point(&s);
            let _ = parse_number(&s);
        }
        // Arbitrary bytes (lossily decoded), and mutations of a valid answer.
        let valid = "The object is a car in the CAM_FRONT, location: (+12.3, -4.5), length: 4.5, width: 1.9, height: 1.6, angles in degree: -3.2.";
        for i in 0..20_000u64 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let bytes: Vec<u8> = if i % 2 == 0 {
                (0..(x % 200))
                    .map(|j| (x.rotate_left(j as u32) & 0xff) as u8)
                    .collect()
            } else {
                let mut b = valid.as_bytes().to_vec();
                let at = (x % b.len() as u64) as usize;
                b[at] = (x >> 8) as u8;
                b.truncate(((x >> 16) % (b.len() as u64 + 1)) as usize);
                b
            };
            let s = String::from_utf8_lossy(&bytes);
            let _ = parse_objects(&s);
            let _ = parse_number(&s);
            let _ = parse_point(&s);
            let _ = crate::eval::planning::parse_waypoints(&s);
        }
    }
}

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

/// A unit written after a number.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Unit {
    /// A length, in metres per unit.
    Length(f64),
    /// An angle, in degrees per unit.
    Angle(f64),
}

/// The unit words an answer may write after a number (lower case), longest
/// first so that `meters` is not read as `m`.
const UNITS: [(&str, Unit); 17] = [
    ("centimeters", Unit::Length(0.01)),
    ("centimetres", Unit::Length(0.01)),
    ("kilometers", Unit::Length(1000.0)),
    ("kilometres", Unit::Length(1000.0)),
    ("meters", Unit::Length(1.0)),
    ("metres", Unit::Length(1.0)),
    ("meter", Unit::Length(1.0)),
    ("metre", Unit::Length(1.0)),
    ("degrees", Unit::Angle(1.0)),
    ("degree", Unit::Angle(1.0)),
    ("radians", Unit::Angle(180.0 / std::f64::consts::PI)),
    ("radian", Unit::Angle(180.0 / std::f64::consts::PI)),
    ("deg", Unit::Angle(1.0)),
    ("rad", Unit::Angle(180.0 / std::f64::consts::PI)),
    ("cm", Unit::Length(0.01)),
    ("km", Unit::Length(1000.0)),
    ("m", Unit::Length(1.0)),
];

/// A unit word at the start of `s` (after spaces; `°` too), ending at a word
/// boundary, and the rest.
fn unit(s: &str) -> Option<(Unit, &str)> {
    let t = s.trim_start();
    if let Some(rest) = t.strip_prefix('°') {
        return Some((Unit::Angle(1.0), rest));
    }
    for (word, u) in UNITS {
        if let Some(rest) = t.strip_prefix(word)
            && !rest.starts_with(|c: char| c.is_ascii_alphanumeric() || c == '_')
        {
            return Some((u, rest));
        }
    }
    None
}

/// A number and the unit written after it, if any.
fn measure(s: &str) -> Option<(f64, Option<Unit>, &str)> {
    let (v, rest) = number(s)?;
    match unit(rest) {
        Some((u, rest)) => Some((v, Some(u), rest)),
        None => Some((v, None, rest)),
    }
}

/// A length in metres: `v` in its unit (metres when none); `None` for an angle's unit.
fn metres(v: f64, u: Option<Unit>) -> Option<f64> {
    match u {
        None => Some(v),
        Some(Unit::Length(f)) => Some(v * f),
        Some(Unit::Angle(_)) => None,
    }
}

/// `(x, y)` at the start of `s` (after spaces), in metres (each number may
/// carry a length unit).
fn pair(s: &str) -> Option<([f64; 2], &str)> {
    let s = s.trim_start().strip_prefix('(')?;
    let (x, ux, s) = measure(s)?;
    let s = s.trim_start().strip_prefix(',')?;
    let (y, uy, s) = measure(s)?;
    let s = s.trim_start().strip_prefix(')')?;
    Some(([metres(x, ux)?, metres(y, uy)?], s))
}

/// The value of `key: <number>[ unit]` in `s` (first occurrence of a key
/// followed by a colon and a number), with its unit.
fn keyed(s: &str, keys: &[&str]) -> Option<(f64, Option<Unit>, usize)> {
    for (k, key) in keys.iter().enumerate() {
        let mut from = 0;
        while let Some(pos) = s[from..].find(key) {
            let after = &s[from + pos + key.len()..];
            if let Some(rest) = after.trim_start().strip_prefix(':')
                && let Some((v, u, _)) = measure(rest)
            {
                return Some((v, u, k));
            }
            from += pos + key.len();
        }
    }
    None
}

/// A size read by `keyed`, in metres.
fn keyed_metres(s: &str, key: &str) -> Option<f64> {
    keyed(s, &[key]).and_then(|(v, u, _)| metres(v, u))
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
        let length = keyed_metres(fields, "length");
        let width = keyed_metres(fields, "width");
        let height = keyed_metres(fields, "height");
        // The key may name the unit ("angles in radians"); a unit after the
        // number wins; degrees when neither says.
        const YAW_KEYS: [(&str, f64); 9] = [
            ("angles in radians", 180.0 / std::f64::consts::PI),
            ("angle in radians", 180.0 / std::f64::consts::PI),
            ("angles in degrees", 1.0),
            ("angles in degree", 1.0),
            ("angle in degrees", 1.0),
            ("angle in degree", 1.0),
            ("angles", 1.0),
            ("angle", 1.0),
            ("yaw", 1.0),
        ];
        let keys: Vec<&str> = YAW_KEYS.iter().map(|k| k.0).collect();
        let yaw = keyed(fields, &keys).and_then(|(v, u, k)| match u {
            None => Some(v * YAW_KEYS[k].1),
            Some(Unit::Angle(f)) => Some(v * f),
            Some(Unit::Length(_)) => None,
        });
        // Positions and sizes beyond MAX_METRES cannot be a driving scene's,
        // and overflow areas into inf / NaN IoUs: such an object is unparsed.
        // A size of zero or less is no box: unparsed, for mIoU and the
        // detection errors alike.
        let sane = |v: f64| v.abs() <= MAX_METRES;
        let size = |v: f64| v > 0.0 && v <= MAX_METRES;
        if let (Some(length), Some(width), Some(yaw_deg)) = (length, width, yaw)
            && sane(xy[0])
            && sane(xy[1])
            && size(length)
            && size(width)
            && height.is_none_or(size)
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

pub use super::yes_no::parse_yes_no;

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

/// Words after which a number numbers something instead of measuring it
/// ("object 2", "arrow #1").
const NUMBERING_BEFORE: [&str; 8] = [
    "object", "objects", "arrow", "arrows", "number", "no", "#", "cam",
];
/// Words after which a number counts something ("2 objects").
const COUNTED_AFTER: [&str; 8] = [
    "object", "objects", "arrow", "arrows", "st", "nd", "rd", "th",
];

/// A distance in metres (SR-03) as the answer gives it: a number with a
/// length unit (`m`, `metres`, `cm`, `km`, ...) converted to metres, else the
/// one bare number; numbers that number or count things ("object 2", "the
/// 2 objects", "1st") are skipped. Distances that disagree, several bare
/// numbers, or a bare number beside a measured one are ambiguous: `None`
/// (unparsed).
pub fn parse_distance(text: &str) -> Option<f64> {
    let lower = text.to_lowercase();
    let b = lower.as_bytes();
    let mut with_unit: Vec<f64> = Vec::new();
    let mut bare: Vec<f64> = Vec::new();
    let mut last_numbering: Option<usize> = None;
    let mut i = 0;
    while i < b.len() {
        let starts = b[i].is_ascii_digit()
            || ((b[i] == b'+' || b[i] == b'-' || b[i] == b'.')
                && b.get(i + 1).is_some_and(u8::is_ascii_digit));
        let after_word = i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'.');
        if !(starts && after_word && lower.is_char_boundary(i)) {
            i += 1;
            continue;
        }
        let Some((v, u, rest)) = measure(&lower[i..]) else {
            i += 1;
            continue;
        };
        let end = lower.len() - rest.len();
        let before = lower[..i]
            .trim_end()
            .rsplit(|c: char| !(c.is_alphanumeric() || c == '#'))
            .next()
            .unwrap_or("");
        let before = before.strip_suffix('#').map_or(before, |_| "#");
        let next_word: String = lower[end..]
            .trim_start()
            .chars()
            .take_while(|c| c.is_alphanumeric())
            .collect();
        let glued = lower[end..].starts_with(|c: char| c.is_ascii_alphabetic());
        // "objects 1 and 2": a number right after a numbering one (joined
        // by `and`, `or`, `&` or a comma) numbers too.
        let continues = last_numbering.is_some_and(|e: usize| {
            matches!(
                lower[e..i].trim().trim_end_matches('#').trim(),
                "and" | "or" | "," | "&" | "and object" | "and arrow"
            )
        });
        let numbering = continues
            || NUMBERING_BEFORE.contains(&before)
            || lower[..i].trim_end().ends_with('#')
            || (u.is_none() && COUNTED_AFTER.contains(&next_word.as_str()))
            || (u.is_none() && glued);
        last_numbering = numbering.then_some(end);
        if !numbering {
            match u {
                Some(Unit::Length(f)) => with_unit.push(v * f),
                Some(Unit::Angle(_)) => {}
                None => bare.push(v),
            }
        }
        i = end.max(i + 1);
    }
    let agree = |vs: &[f64]| {
        let first = *vs.first()?;
        vs.iter()
            .all(|v| (v - first).abs() <= 1e-9 * first.abs().max(1.0))
            .then_some(first)
    };
    if !with_unit.is_empty() {
        // A bare number beside measured ones ("between 20 and 30 m") may be
        // either; the answer is ambiguous.
        if bare.is_empty() {
            agree(&with_unit)
        } else {
            None
        }
    } else if bare.len() == 1 {
        Some(bare[0])
    } else {
        None
    }
}

/// The first number in the answer.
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
        assert_eq!(parse_distance("17.9"), Some(17.9));
        assert_eq!(parse_distance("about 12 meters"), Some(12.0));
        assert_eq!(parse_distance("CAM2 is 3.5 m"), Some(3.5));
    }

    #[test]
    fn distances_read_units_and_skip_numbering() {
        for (text, want) in [
            ("24.9", Some(24.9)),
            ("24.9 m", Some(24.9)),
            ("24.9m.", Some(24.9)),
            ("Object 1 and object 2 are 24.9 m apart.", Some(24.9)),
            ("The 2 objects are 24.9 meters apart.", Some(24.9)),
            ("the 2 objects are 24.9 apart", Some(24.9)),
            ("2490 cm", Some(24.9)),
            ("0.0249 km", Some(24.9)),
            ("24.9 m (2490 cm)", Some(24.9)),
            (
                "The 1st and the 2nd object are 24.9 metres apart.",
                Some(24.9),
            ),
            ("Arrow #1 points 24.9 m from arrow #2.", Some(24.9)),
            ("Between 20 and 30 meters.", None),
            ("12 or 13", None),
            ("objects 1 and 2", None),
            ("far", None),
        ] {
            let got = parse_distance(text);
            match (got, want) {
                (Some(g), Some(w)) => assert!((g - w).abs() < 1e-9, "{text:?}: {g}"),
                _ => assert_eq!(got, want, "{text:?}"),
            }
        }
    }

    #[test]
    fn object_sizes_and_angles_read_their_units() {
        let p = parse_object(
            "The object is a car, location: (12.3 m, -4.5 m), length: 450 cm, width: 1.9 m, height: 160 cm, \
             angles in radians: 1.5707963267948966.",
        )
        .unwrap();
        assert!((p.length - 4.5).abs() < 1e-12 && (p.height.unwrap() - 1.6).abs() < 1e-12);
        assert!((p.yaw_deg - 90.0).abs() < 1e-9, "{}", p.yaw_deg);
        assert_eq!((p.x, p.y, p.width), (12.3, -4.5, 1.9));
        let p = parse_object("location: (1, 2), length: 4, width: 2, angle: 0.5 rad").unwrap();
        assert!((p.yaw_deg - 0.5f64.to_degrees()).abs() < 1e-9);
        let p = parse_object("location: (1, 2), length: 4, width: 2, yaw: 30°").unwrap();
        assert_eq!(p.yaw_deg, 30.0);
        // A size in an angle's unit, or an angle in a length's, is not read.
        assert_eq!(
            parse_object("location: (1, 2), length: 4 deg, width: 2, angle: 3"),
            None
        );
        assert_eq!(
            parse_object("location: (1, 2), length: 4, width: 2, angle: 3 m"),
            None
        );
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
            let _ = parse_distance(&s);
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
            let _ = parse_distance(&s);
            let _ = parse_point(&s);
            let _ = crate::eval::planning::parse_waypoints(&s);
        }
    }
}

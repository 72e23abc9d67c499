//! The BEV distance groups of the grounding benchmark.

/// A BEV distance group from the ego, in metres: `[0, 15)`, `[15, 30)`,
/// `[30, 45)` and the rest. Written as its name (`"0-15"`, `"15-30"`,
/// `"30-45"`, `"45-inf"`) in benchmark records and reports; reading any
/// other name is an error that lists the four.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(try_from = "String", into = "String")]
pub enum DistanceRange {
    /// `[0, 15)` m.
    To15,
    /// `[15, 30)` m.
    To30,
    /// `[30, 45)` m.
    To45,
    /// 45 m and beyond.
    Beyond45,
}

impl DistanceRange {
    /// The four groups, nearest first.
    pub const ALL: [DistanceRange; 4] = [
        DistanceRange::To15,
        DistanceRange::To30,
        DistanceRange::To45,
        DistanceRange::Beyond45,
    ];

    /// The group's name: `"0-15"`, `"15-30"`, `"30-45"` or `"45-inf"`.
    pub fn name(self) -> &'static str {
        match self {
            DistanceRange::To15 => "0-15",
            DistanceRange::To30 => "15-30",
            DistanceRange::To45 => "30-45",
            DistanceRange::Beyond45 => "45-inf",
        }
    }

    /// Its bounds in metres, `[low, high)`.
    pub fn bounds(self) -> (f64, f64) {
        match self {
            DistanceRange::To15 => (0.0, 15.0),
            DistanceRange::To30 => (15.0, 30.0),
            DistanceRange::To45 => (30.0, 45.0),
            DistanceRange::Beyond45 => (45.0, f64::INFINITY),
        }
    }

    /// The group of a BEV distance in metres: [`DistanceRange::Beyond45`]
    /// for anything not in a finite group (NaN included).
    pub fn of(distance_m: f64) -> DistanceRange {
        DistanceRange::ALL
            .into_iter()
            .find(|r| {
                let (lo, hi) = r.bounds();
                distance_m >= lo && distance_m < hi
            })
            .unwrap_or(DistanceRange::Beyond45)
    }
}

impl std::fmt::Display for DistanceRange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // `pad`, so a width in the format string lines tables up.
        f.pad(self.name())
    }
}

impl TryFrom<String> for DistanceRange {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        DistanceRange::ALL
            .into_iter()
            .find(|r| r.name() == s)
            .ok_or_else(|| format!("range {s:?} is not one of 0-15, 15-30, 30-45, 45-inf"))
    }
}

impl From<DistanceRange> for String {
    fn from(r: DistanceRange) -> String {
        r.name().to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn groups_by_distance_and_reads_back_only_the_four_names() {
        let of = |d: f64| DistanceRange::of(d).name();
        assert_eq!(
            [0.0, 14.99, 15.0, 29.99, 30.0, 44.99, 45.0, 1e9, f64::NAN].map(of),
            [
                "0-15", "0-15", "15-30", "15-30", "30-45", "30-45", "45-inf", "45-inf", "45-inf"
            ]
        );
        for r in DistanceRange::ALL {
            let text = serde_json::to_string(&r).unwrap();
            assert_eq!(text, format!("\"{}\"", r.name()));
            assert_eq!(serde_json::from_str::<DistanceRange>(&text).unwrap(), r);
        }
        assert_eq!(format!("[{:<7}]", DistanceRange::To15), "[0-15   ]");
        let err = serde_json::from_str::<DistanceRange>("\"60-90\"").unwrap_err();
        assert!(
            err.to_string()
                .contains("range \"60-90\" is not one of 0-15, 15-30, 30-45, 45-inf"),
            "{err}"
        );
    }
}

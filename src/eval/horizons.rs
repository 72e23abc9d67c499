//! What both planning evaluators (saqa's own and the end-to-end codes')
//! share: a metric at 1 / 2 / 3 s, the ego footprint's size, and the means
//! over samples and steps.

use serde::Serialize;

use crate::bench::planning::STEPS;

/// Length of the ego footprint the collision tests use, metres (OmniDrive's,
/// VAD's and UniAD's alike).
pub const EGO_LENGTH_M: f64 = 4.084;
/// Width of the ego footprint, metres.
pub const EGO_WIDTH_M: f64 = 1.85;

/// Metric values at 1 / 2 / 3 s and their mean.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Horizons {
    /// At 1 s (waypoints 1 and 2).
    #[serde(rename = "1s")]
    pub s1: f64,
    /// At 2 s (waypoints 1 to 4).
    #[serde(rename = "2s")]
    pub s2: f64,
    /// At 3 s (all six waypoints).
    #[serde(rename = "3s")]
    pub s3: f64,
    /// Mean of the three horizons.
    pub avg: f64,
}

impl Horizons {
    /// Per-waypoint values at each horizon's waypoint alone (waypoints 2, 4, 6).
    pub fn at(steps: [f64; STEPS]) -> Horizons {
        Horizons::from([steps[1], steps[3], steps[5]])
    }

    /// Per-waypoint values averaged over the waypoints up to each horizon (1-2, 1-4, 1-6).
    pub fn mean_up_to(steps: [f64; STEPS]) -> Horizons {
        Horizons::from([2, 4, 6].map(|n| steps[..n].iter().sum::<f64>() / n as f64))
    }

    /// The values at 1, 2 and 3 s, with their mean.
    pub fn from(v: [f64; 3]) -> Horizons {
        Horizons {
            s1: v[0],
            s2: v[1],
            s3: v[2],
            avg: (v[0] + v[1] + v[2]) / 3.0,
        }
    }
}

/// The mean over `items` of the arrays `f` gives (0 for none).
pub fn mean_over<T, const N: usize>(items: &[T], f: impl Fn(&T) -> [f64; N]) -> [f64; N] {
    let mut acc = [0.0; N];
    for item in items {
        for (a, v) in acc.iter_mut().zip(f(item)) {
            *a += v;
        }
    }
    acc.map(|a| a / items.len().max(1) as f64)
}

/// Per-step outcomes as 0 / 1, to average.
pub fn flags<const N: usize>(b: [bool; N]) -> [f64; N] {
    b.map(|b| f64::from(u8::from(b)))
}

//! Writes saqa's answers on deterministic random cases, for
//! `scripts/crosscheck` to compare against the references (shapely for IoU,
//! pycocoevalcap for BLEU / ROUGE-L / CIDEr-D, an independent Python + OpenCV
//! implementation of the planning rules, shapely's `unary_union` for the
//! road-boundary union).
//!
//! Usage: `crosscheck_dump OUT.json [N]`.

use saqa::eval::grounding;
use saqa::eval::language;
use saqa::eval::planning::{DrivablePolygon, PlanningGt, Protocol, ego_cells, score_sample};
use saqa::geometry::{BevBox, bev_iou};
use saqa::scene::DetectionClass;
use serde_json::json;

/// xorshift64*: the cases only need to be fixed, not good.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn f(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn n(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let out = args
        .get(1)
        .ok_or_else(|| anyhow::anyhow!("usage: crosscheck_dump OUT.json [N]"))?;
    let n: usize = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(300);
    let mut rng = Rng(0x5eed_1234_abcd_ef01);

    let mut iou = Vec::new();
    for i in 0..n {
        let a = [
            rng.f(-5.0, 5.0),
            rng.f(-5.0, 5.0),
            rng.f(0.3, 6.0),
            rng.f(0.3, 3.0),
            rng.f(-3.2, 3.2),
        ];
        let b = if i % 8 == 1 {
            // The same box: every edge coincides.
            a
        } else if i % 8 == 3 {
            // Slid along its heading, or turned by a quarter: collinear or
            // shared edges.
            let (s, c) = a[4].sin_cos();
            let t = rng.f(-1.0, 1.0) * a[2];
            if i % 16 == 3 {
                [a[0] + c * t, a[1] + s * t, a[2], a[3], a[4]]
            } else {
                [a[0], a[1], a[2], a[3], a[4] + std::f64::consts::FRAC_PI_2]
            }
        } else if i % 4 == 0 {
            // Near-duplicates: the hard cases for clipping.
            [
                a[0] + rng.f(-0.3, 0.3),
                a[1] + rng.f(-0.3, 0.3),
                a[2] * rng.f(0.8, 1.2),
                a[3] * rng.f(0.8, 1.2),
                a[4] + rng.f(-0.2, 0.2),
            ]
        } else {
            [
                rng.f(-5.0, 5.0),
                rng.f(-5.0, 5.0),
                rng.f(0.3, 6.0),
                rng.f(0.3, 3.0),
                rng.f(-3.2, 3.2),
            ]
        };
        let bb = |v: [f64; 5]| BevBox {
            x: v[0],
            y: v[1],
            length: v[2],
            width: v[3],
            yaw_rad: v[4],
        };
        iou.push(json!({"a": a, "b": b, "saqa": bev_iou(&bb(a), &bb(b))}));
    }

    // nuScenes' true-positive errors on random box pairs (the devkit's
    // center_distance, scale_iou and yaw_diff).
    let mut detection = Vec::new();
    for i in 0..n {
        let class = DetectionClass::ALL[i % DetectionClass::ALL.len()];
        let gt_c = [rng.f(-50.0, 50.0), rng.f(-50.0, 50.0), rng.f(-2.0, 2.0)];
        let pred_c = [
            gt_c[0] + rng.f(-4.0, 4.0),
            gt_c[1] + rng.f(-4.0, 4.0),
            gt_c[2] + rng.f(-1.0, 1.0),
        ];
        let gt_s = [rng.f(0.3, 12.0), rng.f(0.3, 3.0), rng.f(0.5, 4.0)];
        let pred_s = gt_s.map(|v| v * rng.f(0.5, 1.5));
        let (gt_yaw, pred_yaw) = (rng.f(-3.2, 3.2), rng.f(-3.2, 3.2));
        detection.push(json!({
            "class": class.name(),
            "gt": {"center": gt_c, "size_lwh": gt_s, "yaw": gt_yaw},
            "pred": {"center": pred_c, "size_lwh": pred_s, "yaw": pred_yaw},
            "center_distance": grounding::center_distance(gt_c, pred_c),
            "scale_iou": grounding::scale_iou(gt_s, pred_s),
            "yaw_diff": grounding::yaw_diff(gt_yaw, pred_yaw, grounding::yaw_period(class)),
        }));
    }

    let vocab = [
        "go",
        "straight",
        "turn",
        "left",
        "right",
        "at",
        "the",
        "intersection",
        "slow",
        "down",
        "and",
        "stop",
        "keep",
        "going",
        "lane",
        "car",
        "ahead",
        "yield",
        "to",
        "pedestrian",
        "change",
        "wait",
        "for",
        "light",
        "green",
        "red",
        "a",
        "is",
        "there",
        "no",
    ];
    let sentence = |rng: &mut Rng, len: usize| {
        (0..len)
            .map(|_| vocab[rng.n(vocab.len())])
            .collect::<Vec<_>>()
            .join(" ")
    };
    let mut hyps = Vec::new();
    let mut refs = Vec::new();
    for i in 0..n {
        let nr = 1 + rng.n(4);
        let rs: Vec<String> = (0..nr)
            .map(|_| {
                let l = 1 + rng.n(12);
                sentence(&mut rng, l)
            })
            .collect();
        // Half the hypotheses are a reference with a few words changed, so n-grams overlap.
        let hyp = if i % 2 == 0 {
            let mut words: Vec<&str> = rs[0].split(' ').collect();
            for _ in 0..rng.n(3) {
                let j = rng.n(words.len());
                words[j] = vocab[rng.n(vocab.len())];
            }
            words.join(" ")
        } else {
            let hl = 1 + rng.n(12);
            sentence(&mut rng, hl)
        };
        hyps.push(hyp);
        refs.push(rs);
    }
    let scores = language::score(&hyps, &refs);

    let cells = ego_cells();
    let mut planning = Vec::new();
    for _ in 0..n / 2 {
        let speed = rng.f(0.0, 4.0);
        let curve = rng.f(-0.15, 0.15);
        let traj = |rng: &mut Rng, noise: f64| -> Vec<[f64; 2]> {
            (1..=6)
                .map(|k| {
                    let s = speed * k as f64;
                    [
                        s * (curve * k as f64).cos() + rng.f(-noise, noise),
                        s * (curve * k as f64).sin() + rng.f(-noise, noise),
                    ]
                })
                .collect()
        };
        let gt_traj = traj(&mut rng, 0.0);
        let pred = traj(&mut rng, 1.5);
        let obstacles: Vec<Vec<[f64; 5]>> = (0..6)
            .map(|_| {
                (0..rng.n(5))
                    .map(|_| {
                        [
                            rng.f(-5.0, 25.0),
                            rng.f(-6.0, 6.0),
                            rng.f(1.0, 6.0),
                            rng.f(0.5, 2.5),
                            rng.f(-3.2, 3.2),
                        ]
                    })
                    .collect()
            })
            .collect();
        // Half the samples get an obstacle where VAD's point test looks
        // (about 25 m ahead and left of a predicted waypoint).
        let mut obstacles = obstacles;
        if rng.n(2) == 0 {
            let k = rng.n(6);
            obstacles[k].push([
                pred[k][0] + 25.125 + rng.f(-2.0, 2.0),
                pred[k][1] + 25.125 + rng.f(-2.0, 2.0),
                rng.f(1.0, 5.0),
                rng.f(1.0, 3.0),
                rng.f(-3.2, 3.2),
            ]);
        }
        let half = rng.f(2.0, 8.0);
        let drivable = vec![DrivablePolygon {
            exterior: vec![
                [-30.0, -half],
                [60.0, -half + rng.f(-2.0, 2.0)],
                [60.0, half],
                [-30.0, half],
            ],
            holes: if rng.n(2) == 0 {
                vec![vec![[10.0, -1.0], [14.0, -1.0], [14.0, 1.0], [10.0, 1.0]]]
            } else {
                vec![]
            },
        }];
        let gt = PlanningGt {
            sample_token: String::new(),
            protocol: Protocol::Omnidrive,
            gt_trajectory: gt_traj,
            obstacles,
            drivable: Some(drivable),
            boundary: None,
        };
        let pred_steps: [[f64; 2]; saqa::eval::planning::STEPS] =
            pred.as_slice().try_into().expect("six waypoints");
        let score = score_sample(&gt, &pred_steps, &cells).expect("six GT waypoints");
        let (l2, coll, inter) = (score.l2, score.collision, score.intersection);
        planning.push(json!({
            "gt": gt, "pred": pred, "l2": l2, "collision": coll, "intersection": inter,
            "e2e": score.e2e,
        }));
    }

    // Rasters: random polygons (some reaching off the grid) and lines, as fingerprints.
    let mut rasters = Vec::new();
    for i in 0..n / 2 {
        let k = 3 + rng.n(6);
        let (cx, cy) = (rng.f(-100.0, 1100.0), rng.f(-100.0, 1100.0));
        let r = rng.f(2.0, 400.0);
        let ring: Vec<(i64, i64)> = (0..k)
            .map(|_| {
                (
                    (cx + rng.f(-r, r)).round() as i64,
                    (cy + rng.f(-r, r)).round() as i64,
                )
            })
            .collect();
        let mut g = saqa::eval::raster::Grid::default();
        let is_line = i % 3 == 0;
        if is_line {
            g.line(ring[0], ring[1], 1);
        } else {
            g.fill_polygons(std::slice::from_ref(&ring), 1);
        }
        let f = g.fingerprint();
        rasters
            .push(json!({"ring": ring, "line": is_line, "count": f.0, "sum": f.1, "sumsq": f.2}));
    }

    // Unions: sets of star-shaped polygons (some with a hole, either winding),
    // overlapping, touching or apart: BEV-Planner's road_segment + lane union.
    let mut unions = Vec::new();
    let star = |rng: &mut Rng, cx: f64, cy: f64, r: f64| -> Vec<[f64; 2]> {
        // Evenly spread angles with jitter: the centre stays inside (every
        // gap is under pi) and at least 0.19 r from the outline, so a hole of
        // radius 0.15 r around it is inside.
        let k = 4 + rng.n(8);
        let step = std::f64::consts::TAU / k as f64;
        let angles: Vec<f64> = (0..k)
            .map(|j| (j as f64 + rng.f(-0.25, 0.25)) * step)
            .collect();
        let mut ring: Vec<[f64; 2]> = angles
            .iter()
            .map(|a| {
                let rr = r * rng.f(0.5, 1.0);
                [cx + rr * a.cos(), cy + rr * a.sin()]
            })
            .collect();
        if rng.n(2) == 0 {
            ring.reverse();
        }
        ring
    };
    for i in 0..n / 2 {
        let count = 1 + rng.n(8);
        let spread = if i % 3 == 0 { 5.0 } else { 30.0 };
        let polygons: Vec<DrivablePolygon> = (0..count)
            .map(|j| {
                let (cx, cy) = (rng.f(-spread, spread), rng.f(-spread, spread));
                if i % 5 == 0 && j % 2 == 0 {
                    // Axis-aligned rectangles sharing edges and corners.
                    let (x0, y0) = (cx.round(), cy.round());
                    let (w, h) = (1.0 + rng.n(10) as f64, 1.0 + rng.n(10) as f64);
                    return DrivablePolygon {
                        exterior: vec![[x0, y0], [x0 + w, y0], [x0 + w, y0 + h], [x0, y0 + h]],
                        holes: vec![],
                    };
                }
                let r = rng.f(2.0, 15.0);
                let exterior = star(&mut rng, cx, cy, r);
                let holes = if rng.n(3) == 0 {
                    vec![star(&mut rng, cx, cy, r * 0.15)]
                } else {
                    vec![]
                };
                DrivablePolygon { exterior, holes }
            })
            .collect();
        let merged = saqa::geometry::union(&polygons);
        unions.push(json!({"polygons": polygons, "union": merged}));
    }

    let dump = json!({
        "unions": unions,
        "rasters": rasters,
        "iou": iou,
        "detection": detection,
        "language": {
            "hyps": hyps, "refs": refs,
            "bleu": [scores.bleu_1, scores.bleu_2, scores.bleu_3, scores.bleu_4],
            "rouge_l": scores.rouge_l, "cider": scores.cider, "cider_per_item": scores.cider_per_item,
        },
        "planning": planning,
    });
    std::fs::write(out, serde_json::to_vec(&dump)?)?;
    println!(
        "wrote {out}: {} IoU cases, {} language items, {} planning samples",
        n,
        n,
        n / 2
    );
    Ok(())
}

//! The Gradual Fusion Q-Former's contract (the book's `docs/src/model.md`), on tiny CPU tensors.
#![cfg(feature = "model")]

mod common;

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use nalgebra::{Isometry3, Vector3};
use saqa::model::{
    BlockContext, GatedCrossAttention, GatedFusionBlock, MemoryBank, MemoryEntry, QFormer,
    QFormerConfig, QFormerInputs, separate_softmax_heads,
};

fn randn(shape: &[usize], seed: u64, dtype: DType) -> Tensor {
    // A fixed pseudo-random fill (candle's own RNG is not seedable on CPU).
    let v = common::uniform_values(shape.iter().product(), seed);
    Tensor::from_vec(v, shape, &Device::Cpu)
        .unwrap()
        .to_dtype(dtype)
        .unwrap()
}

fn tiny() -> QFormerConfig {
    QFormerConfig {
        d_model: 16,
        n_heads: 4,
        n_layers: 2,
        n_carrier: 3,
        n_instance: 5,
        n_propagated: 2,
        n_memory: 4,
        ffn_dim: 32,
        n_classes: 10,
        llm_dim: 12,
        pe_freqs: 2,
        depth_bins: 2,
    }
}

struct World {
    image: Tensor,
    frustum: Tensor,
    points: Tensor,
    xyz: Tensor,
    memory: Tensor,
    memory_ref: Tensor,
    prop: Tensor,
    prop_ref: Tensor,
}

fn world(cfg: &QFormerConfig, dtype: DType) -> World {
    let d = cfg.d_model;
    World {
        image: randn(&[2, 7, d], 1, dtype),
        frustum: randn(&[2, 7, cfg.depth_bins * 3], 2, dtype)
            .affine(0.5, 0.5)
            .unwrap(),
        points: randn(&[2, 9, d], 3, dtype),
        xyz: randn(&[2, 9, 3], 4, dtype).affine(0.5, 0.5).unwrap(),
        memory: randn(&[2, cfg.n_memory, d], 5, dtype),
        memory_ref: randn(&[2, cfg.n_memory, 3], 6, dtype)
            .affine(0.5, 0.5)
            .unwrap(),
        prop: randn(&[2, cfg.n_propagated, d], 7, dtype),
        prop_ref: randn(&[2, cfg.n_propagated, 3], 8, dtype)
            .affine(0.5, 0.5)
            .unwrap(),
    }
}

fn inputs<'a>(w: &'a World, with_points: bool) -> QFormerInputs<'a> {
    QFormerInputs {
        image_feats: &w.image,
        image_frustum: &w.frustum,
        points: with_points.then_some((&w.points, &w.xyz)),
        memory: Some((&w.memory, &w.memory_ref)),
        propagated: Some((&w.prop, &w.prop_ref)),
    }
}

fn model(cfg: QFormerConfig, dtype: DType) -> (VarMap, QFormer) {
    let vm = VarMap::new();
    let m = QFormer::new(cfg, VarBuilder::from_varmap(&vm, dtype, &Device::Cpu)).unwrap();
    (vm, m)
}

fn set_var(vm: &VarMap, name: &str, value: &Tensor) {
    let data = vm.data().lock().unwrap();
    data.get(name)
        .unwrap_or_else(|| panic!("no var {name}"))
        .set(value)
        .unwrap();
}

#[test]
fn zero_gate_block_equals_image_only() {
    let vm = VarMap::new();
    let block = GatedFusionBlock::new(
        16,
        4,
        32,
        VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu),
    )
    .unwrap();
    let (l, l_pe) = (
        randn(&[2, 6, 16], 11, DType::F32),
        randn(&[2, 6, 16], 12, DType::F32),
    );
    let (m, m_pe) = (
        randn(&[2, 3, 16], 13, DType::F32),
        randn(&[2, 3, 16], 14, DType::F32),
    );
    let (fi, pi) = (
        randn(&[2, 5, 16], 15, DType::F32),
        randn(&[2, 5, 16], 16, DType::F32),
    );
    let (fp, pp) = (
        randn(&[2, 8, 16], 17, DType::F32),
        randn(&[2, 8, 16], 18, DType::F32),
    );
    let ctx = |points| BlockContext {
        memory: Some((&m, &m_pe)),
        mask: None,
        image: (&fi, &pi),
        points,
    };
    let fused = block.forward(&l, &l_pe, &ctx(Some((&fp, &pp)))).unwrap();
    let image_only = block.forward(&l, &l_pe, &ctx(None)).unwrap();
    assert_eq!(common::bits(&fused), common::bits(&image_only));
}

#[test]
fn zero_gate_model_equals_image_only() {
    let cfg = tiny();
    let (_vm, m) = model(cfg, DType::F32);
    let w = world(&cfg, DType::F32);
    let fused = m.forward(&inputs(&w, true)).unwrap();
    let image_only = m.forward(&inputs(&w, false)).unwrap();
    assert_eq!(
        common::bits(&fused.instances),
        common::bits(&image_only.instances)
    );
    assert_eq!(
        common::bits(&fused.llm_tokens),
        common::bits(&image_only.llm_tokens)
    );
    assert_eq!(
        fused.instances.dims(),
        &[2, cfg.n_instance + cfg.n_propagated, 16]
    );
}

#[test]
fn at_init_points_get_no_gradient_and_every_gate_does() {
    let cfg = tiny();
    let (vm, m) = model(cfg, DType::F32);
    let w = world(&cfg, DType::F32);
    let points = Var::from_tensor(&w.points).unwrap();
    let out = m
        .forward(&QFormerInputs {
            points: Some((points.as_tensor(), &w.xyz)),
            ..inputs(&w, true)
        })
        .unwrap();
    let parts = [
        &out.instances,
        &out.llm_tokens,
        &out.class_logits,
        &out.centers,
        &out.sizes,
        &out.yaw_sin_cos,
    ];
    let loss = parts
        .iter()
        .map(|t| t.sqr().unwrap().sum_all().unwrap())
        .reduce(|a, b| (a + b).unwrap())
        .unwrap();
    let grads = loss.backward().unwrap();
    let gp = grads
        .get(points.as_tensor())
        .expect("points are in the graph");
    assert!(
        gp.flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap()
            .iter()
            .all(|v| *v == 0.0),
        "no gradient reaches F_P at init"
    );
    let data = vm.data().lock().unwrap();
    for layer in 0..cfg.n_layers {
        let g = data.get(&format!("block{layer}.cross_attn.gate")).unwrap();
        let gg = grads.get(g.as_tensor()).unwrap().to_vec1::<f32>().unwrap();
        assert!(
            gg.iter().all(|v| *v != 0.0 && v.is_finite()),
            "layer {layer} gate grads {gg:?}"
        );
    }
    // Every parameter receives a finite gradient.
    for (name, var) in data.iter() {
        let g = grads
            .get(var.as_tensor())
            .unwrap_or_else(|| panic!("{name} gets no gradient"));
        assert!(
            g.flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
                .iter()
                .all(|v| v.is_finite()),
            "{name}"
        );
    }
}

#[test]
fn opening_one_gate_changes_only_that_head() {
    let vm = VarMap::new();
    let attn = GatedCrossAttention::new(
        16,
        4,
        VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu),
    )
    .unwrap();
    let (x, x_pe) = (
        randn(&[1, 6, 16], 21, DType::F32),
        randn(&[1, 6, 16], 22, DType::F32),
    );
    let (fi, pi) = (
        randn(&[1, 5, 16], 23, DType::F32),
        randn(&[1, 5, 16], 24, DType::F32),
    );
    let (fp, pp) = (
        randn(&[1, 8, 16], 25, DType::F32),
        randn(&[1, 8, 16], 26, DType::F32),
    );
    let before = attn.heads(&x, &x_pe, (&fi, &pi), Some((&fp, &pp))).unwrap();
    set_var(
        &vm,
        "gate",
        &Tensor::new(&[0.0f32, 0.0, 0.7, 0.0], &Device::Cpu).unwrap(),
    );
    let after = attn.heads(&x, &x_pe, (&fi, &pi), Some((&fp, &pp))).unwrap();
    for h in 0..4 {
        let (b, a) = (
            before.narrow(1, h, 1).unwrap(),
            after.narrow(1, h, 1).unwrap(),
        );
        if h == 2 {
            assert_ne!(common::bits(&b), common::bits(&a));
        } else {
            assert_eq!(common::bits(&b), common::bits(&a), "head {h} changed");
        }
    }
}

#[test]
fn separate_softmax_matches_a_naive_f64_reference() {
    let (b, h, nq, ni, np, dh) = (1, 2, 3, 4, 5, 3);
    let q = randn(&[b, h, nq, dh], 31, DType::F64);
    let (ki, vi) = (
        randn(&[b, h, ni, dh], 32, DType::F64),
        randn(&[b, h, ni, dh], 33, DType::F64),
    );
    let (kp, vp) = (
        randn(&[b, h, np, dh], 34, DType::F64),
        randn(&[b, h, np, dh], 35, DType::F64),
    );
    let gate = Tensor::new(&[0.4f64, -1.3], &Device::Cpu).unwrap();
    let got: Vec<Vec<Vec<f64>>> = separate_softmax_heads(&q, &ki, &vi, Some((&kp, &vp)), &gate)
        .unwrap()
        .squeeze(0)
        .unwrap()
        .to_vec3()
        .unwrap();
    let v4 = |t: &Tensor| t.squeeze(0).unwrap().to_vec3::<f64>().unwrap();
    let (q, ki, vi, kp, vp) = (v4(&q), v4(&ki), v4(&vi), v4(&kp), v4(&vp));
    let attend = |qr: &[f64], k: &[Vec<f64>], v: &[Vec<f64>]| -> Vec<f64> {
        let s: Vec<f64> = k
            .iter()
            .map(|kr| qr.iter().zip(kr).map(|(a, b)| a * b).sum::<f64>() / (dh as f64).sqrt())
            .collect();
        let m = s.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let e: Vec<f64> = s.iter().map(|x| (x - m).exp()).collect();
        let z: f64 = e.iter().sum();
        (0..dh)
            .map(|j| e.iter().zip(v).map(|(w, vr)| w / z * vr[j]).sum())
            .collect()
    };
    let gates = [0.4f64.tanh(), (-1.3f64).tanh()];
    for hh in 0..h {
        for r in 0..nq {
            let a = attend(&q[hh][r], &ki[hh], &vi[hh]);
            let p = attend(&q[hh][r], &kp[hh], &vp[hh]);
            for j in 0..dh {
                let want = a[j] + gates[hh] * p[j];
                assert!(
                    (got[hh][r][j] - want).abs() < 1e-12,
                    "h{hh} r{r} j{j}: {} vs {want}",
                    got[hh][r][j]
                );
            }
        }
    }
}

#[test]
fn finite_difference_gradient_of_a_tiny_gated_attention() {
    let vm = VarMap::new();
    let attn =
        GatedCrossAttention::new(4, 2, VarBuilder::from_varmap(&vm, DType::F64, &Device::Cpu))
            .unwrap();
    set_var(
        &vm,
        "gate",
        &Tensor::new(&[0.3f64, -0.2], &Device::Cpu).unwrap(),
    );
    let (x, x_pe) = (
        randn(&[1, 3, 4], 41, DType::F64),
        randn(&[1, 3, 4], 42, DType::F64),
    );
    let (fi, pi) = (
        randn(&[1, 4, 4], 43, DType::F64),
        randn(&[1, 4, 4], 44, DType::F64),
    );
    let (fp, pp) = (
        randn(&[1, 5, 4], 45, DType::F64),
        randn(&[1, 5, 4], 46, DType::F64),
    );
    let weights = randn(&[1, 3, 4], 47, DType::F64);
    let loss = || {
        attn.forward(&x, &x_pe, (&fi, &pi), Some((&fp, &pp)))
            .unwrap()
            .mul(&weights)
            .unwrap()
            .sum_all()
            .unwrap()
            .to_scalar::<f64>()
            .unwrap()
    };
    let data = vm.data().lock().unwrap().clone();
    let out = attn
        .forward(&x, &x_pe, (&fi, &pi), Some((&fp, &pp)))
        .unwrap()
        .mul(&weights)
        .unwrap()
        .sum_all()
        .unwrap();
    let grads = out.backward().unwrap();
    let mut checked = 0;
    for (name, var) in &data {
        let g = grads
            .get(var.as_tensor())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f64>()
            .unwrap();
        let base = var
            .as_tensor()
            .flatten_all()
            .unwrap()
            .to_vec1::<f64>()
            .unwrap();
        for i in (0..base.len()).step_by(3) {
            let eps = 1e-6;
            let mut plus = base.clone();
            plus[i] += eps;
            var.set(&Tensor::from_vec(plus, var.shape(), &Device::Cpu).unwrap())
                .unwrap();
            let lp = loss();
            let mut minus = base.clone();
            minus[i] -= eps;
            var.set(&Tensor::from_vec(minus, var.shape(), &Device::Cpu).unwrap())
                .unwrap();
            let lm = loss();
            var.set(&Tensor::from_vec(base.clone(), var.shape(), &Device::Cpu).unwrap())
                .unwrap();
            let numeric = (lp - lm) / (2.0 * eps);
            assert!(
                (numeric - g[i]).abs() <= 1e-6 * (1.0 + numeric.abs()),
                "{name}[{i}]: analytic {} vs numeric {numeric}",
                g[i]
            );
            checked += 1;
        }
    }
    assert!(checked > 20);
}

#[test]
fn memory_bank_rules() {
    let e = |score: f32, x: f64, t: i64| MemoryEntry {
        embedding: vec![score],
        point_in_ego: [x, 0.0, 0.0],
        score,
        timestamp_us: t,
    };
    let mut bank = MemoryBank::new(4);
    bank.advance("scene-a", &Isometry3::identity());
    bank.push(vec![e(0.1, 1.0, 1), e(0.9, 2.0, 1), e(0.5, 3.0, 1)], 2);
    assert_eq!(
        bank.entries().iter().map(|m| m.score).collect::<Vec<_>>(),
        [0.9, 0.5],
        "top-k by score"
    );
    // The ego moves 1 m forward: remembered points move 1 m back in the new frame.
    let current_from_previous = Isometry3::translation(-1.0, 0.0, 0.0);
    bank.advance("scene-a", &current_from_previous);
    assert_eq!(bank.entries()[0].point_in_ego, [1.0, 0.0, 0.0]);
    bank.push(vec![e(0.3, 5.0, 2), e(0.2, 6.0, 2), e(0.8, 7.0, 2)], 3);
    let order: Vec<(i64, f32)> = bank
        .entries()
        .iter()
        .map(|m| (m.timestamp_us, m.score))
        .collect();
    assert_eq!(
        order,
        [(2, 0.8), (2, 0.3), (2, 0.2), (1, 0.9)],
        "newest first, oldest dropped at capacity"
    );
    bank.advance(
        "scene-b",
        &Isometry3::new(Vector3::new(5.0, 0.0, 0.0), Vector3::zeros()),
    );
    assert!(bank.is_empty(), "a new scene clears the bank");
    assert!(bank.tokens(3).unwrap().is_none());
}

#[test]
fn carrier_tokens_cannot_change_instance_outputs() {
    let cfg = tiny();
    let (vm, m) = model(cfg, DType::F32);
    let w = world(&cfg, DType::F32);
    let before = m.forward(&inputs(&w, true)).unwrap();
    set_var(
        &vm,
        "carrier",
        &randn(&[cfg.n_carrier, 16], 99, DType::F32)
            .affine(3.0, 0.0)
            .unwrap(),
    );
    let after = m.forward(&inputs(&w, true)).unwrap();
    assert_eq!(
        common::bits(&before.instances),
        common::bits(&after.instances)
    );
    assert_ne!(common::bits(&before.carrier), common::bits(&after.carrier));
}

#[test]
fn paper_size_builds_with_the_right_shapes() {
    let cfg = QFormerConfig::paper();
    let (vm, m) = model(cfg, DType::F32);
    let n_params: usize = vm.all_vars().iter().map(|v| v.elem_count()).sum();
    assert!(n_params > 5_000_000, "{n_params}");
    let d = cfg.d_model;
    let (ni, np) = (6 * 4 * 11, 512);
    let w = World {
        image: randn(&[1, ni, d], 1, DType::F32),
        frustum: randn(&[1, ni, cfg.depth_bins * 3], 2, DType::F32)
            .affine(0.5, 0.5)
            .unwrap(),
        points: randn(&[1, np, d], 3, DType::F32),
        xyz: randn(&[1, np, 3], 4, DType::F32).affine(0.5, 0.5).unwrap(),
        memory: randn(&[1, cfg.n_memory, d], 5, DType::F32),
        memory_ref: randn(&[1, cfg.n_memory, 3], 6, DType::F32)
            .affine(0.5, 0.5)
            .unwrap(),
        prop: randn(&[1, cfg.n_propagated, d], 7, DType::F32),
        prop_ref: randn(&[1, cfg.n_propagated, 3], 8, DType::F32)
            .affine(0.5, 0.5)
            .unwrap(),
    };
    let out = m.forward(&inputs(&w, true)).unwrap();
    let nq = cfg.n_instance + cfg.n_propagated;
    assert_eq!(out.instances.dims(), &[1, nq, d]);
    assert_eq!(out.carrier.dims(), &[1, cfg.n_carrier, d]);
    assert_eq!(out.llm_tokens.dims(), &[1, cfg.n_carrier, cfg.llm_dim]);
    assert_eq!(out.class_logits.dims(), &[1, nq, 10]);
    assert_eq!(out.centers.dims(), &[1, nq, 3]);
    assert_eq!(m.gates().unwrap().len(), 6);
}

#[test]
fn safetensors_round_trip_gives_identical_outputs() {
    let cfg = tiny();
    let (vm, m) = model(cfg, DType::F32);
    set_var(
        &vm,
        "block0.cross_attn.gate",
        &Tensor::new(&[0.5f32, -0.1, 0.2, 0.0], &Device::Cpu).unwrap(),
    );
    let w = world(&cfg, DType::F32);
    let before = m.forward(&inputs(&w, true)).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("qformer.safetensors");
    vm.save(&path).unwrap();
    let (mut vm2, _) = model(cfg, DType::F32);
    vm2.load(&path).unwrap();
    let m2 = QFormer::new(cfg, VarBuilder::from_varmap(&vm2, DType::F32, &Device::Cpu)).unwrap();
    let after = m2.forward(&inputs(&w, true)).unwrap();
    assert_eq!(
        common::bits(&before.instances),
        common::bits(&after.instances)
    );
    assert_eq!(
        common::bits(&before.llm_tokens),
        common::bits(&after.llm_tokens)
    );
}

#[test]
fn prompt_reference_points_project_into_their_box() {
    use saqa::model::grounding::{DEPTHS_M, ray_reference_points};
    let db = common::fixtures_db();
    let token = &common::samples_of(&db, "synth-0001")[3];
    let scene = db
        .build_keyframe(token, saqa::nuscenes::KeyframeOptions::default())
        .unwrap();
    let candidates = saqa::tasks::candidates(&scene, &saqa::tasks::TaskConfig::default());
    assert!(candidates.len() > 5);
    for c in candidates {
        let cam = scene.camera(c.camera).unwrap();
        let b = c.box_2d.to_array();
        let refs = ray_reference_points(cam, b);
        assert_eq!(refs.len(), DEPTHS_M.len());
        for (r, depth) in refs.iter().zip(DEPTHS_M) {
            let p = nalgebra::Point3::new(r[0], r[1], r[2]);
            assert!(((cam.camera_from_ego * p).z - depth).abs() < 1e-9);
            let [u, v] = cam.project(&p).unwrap();
            assert!(
                u >= b[0] && u <= b[2] && v >= b[1] && v <= b[3],
                "{u},{v} outside {b:?}"
            );
            assert!(
                (u - (b[0] + b[2]) / 2.0).abs() < 1e-6 && (v - (b[1] + b[3]) / 2.0).abs() < 1e-6
            );
        }
    }
}

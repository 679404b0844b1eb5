//! What ending the handover on IK of the predicted handover point adds to a revision of the
//! executive (`ExecConfig::handover_ik`): the predicted wrist at phase 1 (`human_at`), IK from
//! eq. (7)'s end posture (`CellLayout::handover_posture_near`) and the blend over the 161
//! points of an offer (`retarget_end`), on the shipped model and a shipped plate reach moved
//! 3 cm sideways, 60 % observed.
//!
//! `cargo bench -p aip-cell --bench handover`

use aip_cell::CellLayout;
use aip_core::ipromp::{self, HumanObservation};
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::Vector3;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let layout = CellLayout::default_cell();
    let model = aip_cell::shipped::default_model(&layout).unwrap();
    let sets = aip_cell::shipped::default_demos().unwrap();
    let demo = &sets.iter().find(|s| s.name == "plate").unwrap().demos[0];
    let p = model.get("plate").unwrap();
    let full = HumanObservation::from_trajectory(demo, &p.human_dofs).unwrap();
    let n = full.t.len() * 6 / 10;
    let mut values = full.values.rows(0, n).into_owned();
    values.column_mut(1).add_scalar_mut(0.03);
    let obs = HumanObservation { t: full.t[..n].to_vec(), values };
    let (_, post) = p.condition(&obs, None).unwrap();
    let mean = p.robot_mean(&post, 161);
    let end = || {
        let (m, _) = p.human_at(&post, 1.0);
        Vector3::new(m[0], m[1], m[2])
    };
    let mut check = mean.clone();
    let q_end: Vec<f64> = check.row(160).iter().copied().collect();
    let q = layout.handover_posture_near("plate", &end(), &q_end).expect("IK converges from eq. (7)'s end");
    ipromp::retarget_end(&mut check, &q);
    let moved = q.iter().zip(&q_end).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    eprintln!("eq. (7)'s end moved by at most {moved:.4} rad");

    c.bench_function("handover_ik_end_161_steps", |b| {
        b.iter(|| {
            let mut m = black_box(&mean).clone();
            let q_end: Vec<f64> = m.row(160).iter().copied().collect();
            if let Some(q) = layout.handover_posture_near("plate", &end(), &q_end) {
                ipromp::retarget_end(&mut m, &q);
            }
            black_box(m)
        })
    });
    c.bench_function("copy_161_steps_alone", |b| b.iter(|| black_box(black_box(&mean).clone())));
}

criterion_group!(benches, bench);
criterion_main!(benches);

//! The `wgpu` backend against `flex` (built with `--features wgpu`; `.ci/run` runs it on
//! Mesa's lavapipe, a Vulkan device on the CPU, which speaks for correctness, not speed): one
//! update of every method, a short training run per task family, and a checkpoint written on
//! one device resumed on the other. The two backends sum in different orders, so values agree
//! within a tolerance, not bit for bit.

#![cfg(feature = "wgpu")]

mod common;

use common::{Stopping, agent_on, curve_on, items, small_overrides};
use rand::{Rng, SeedableRng};
use savo::agent::{Acting, Agent};
use savo::catalog::Catalog;
use savo::checkpoint::Checkpoint;
use savo::config::Checked;
use savo::env::ActionSet;
use savo::nn::DeviceKind;
use savo::replay::Batch;
use savo::train::{EvalRecord, JobSpec, Trained, train};
use serde_json::json;
use std::sync::Arc;

const OBS: usize = 4;
const ACT: usize = 2;
const ROWS: usize = 32;

/// How far a greedy action (in [-1, 1]) after the same updates may differ between backends
/// (lavapipe: under 1e-7).
const ACTION_TOLERANCE: f32 = 1e-4;
/// How far a loss or diagnostic of those updates may differ, relative to its size or 1
/// (lavapipe: under 2e-7).
const METRIC_TOLERANCE: f64 = 1e-4;

fn make(
    method: &str,
    config: &Checked,
    set: Option<Arc<ActionSet>>,
    device: DeviceKind,
) -> Option<Box<dyn Agent>> {
    agent_on(method, config, (OBS, ACT), set, device).ok()
}

fn uniform(rng: &mut impl Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-1.0..1.0)).collect()
}

/// A batch of transitions whose actions and extras `agent` made while exploring.
fn batch(agent: &mut dyn Agent, rng: &mut impl Rng) -> Batch {
    let obs = uniform(rng, ROWS * OBS);
    let actions = agent.act(&obs, Acting::Explore(1.0));
    Batch {
        size: ROWS,
        extras: agent.take_extras(),
        actions,
        rewards: uniform(rng, ROWS),
        next_obs: uniform(rng, ROWS * OBS),
        terminated: (0..ROWS).map(|r| (r % 7 == 0) as u8 as f32).collect(),
        obs,
    }
}

/// What an agent gives after its updates: greedy actions at fresh states, and diagnostics.
type Outcome = (Vec<f32>, Vec<(String, f64)>);

/// Three updates on one batch on each backend (flex's outcome first), or none where the method
/// does not run on this kind of action.
fn after_updates(method: &str, set: Option<Arc<ActionSet>>) -> Option<[Outcome; 2]> {
    let config = savo::catalog::Catalog::builtin()
        .schema()
        .resolve(&small_overrides(&[(
            "list_len",
            json!(if method == "td3" { 1 } else { 3 }),
        )]))
        .unwrap();
    let mut flex = make(method, &config, set.clone(), DeviceKind::Flex)?;
    let mut wgpu = make(method, &config, set, DeviceKind::Wgpu).expect("made on flex");
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    let data = batch(flex.as_mut(), &mut rng);
    // The same acting on the other side keeps its generators where flex's are.
    wgpu.act(&data.obs, Acting::Explore(1.0));
    wgpu.take_extras();
    let probe = uniform(&mut rng, 5 * OBS);
    Some([flex, wgpu].map(|mut agent| {
        for _ in 0..3 {
            agent.update(&data);
        }
        (agent.act(&probe, Acting::Greedy), agent.diagnostics())
    }))
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= METRIC_TOLERANCE * a.abs().max(b.abs()).max(1.0)
}

#[test]
fn every_method_updates_on_wgpu_as_on_flex() {
    for method in Catalog::builtin().methods().names() {
        let mut made = 0;
        for set in [None, Some(items())] {
            let discrete = set.is_some();
            let Some([(flex_act, flex_diag), (wgpu_act, wgpu_diag)]) = after_updates(method, set)
            else {
                continue;
            };
            made += 1;

            let label = format!(
                "{method} ({})",
                if discrete { "items" } else { "continuous" }
            );
            let worst = flex_act
                .iter()
                .zip(&wgpu_act)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            assert!(
                worst <= ACTION_TOLERANCE,
                "{label}: greedy actions differ by {worst}: {flex_act:?} against {wgpu_act:?}"
            );
            assert_eq!(
                flex_diag.iter().map(|(n, _)| n).collect::<Vec<_>>(),
                wgpu_diag.iter().map(|(n, _)| n).collect::<Vec<_>>(),
                "{label}"
            );
            for ((name, a), (_, b)) in flex_diag.iter().zip(&wgpu_diag) {
                assert!(
                    close(*a, *b) || (a.is_nan() && b.is_nan()),
                    "{label}: `{name}` is {a} on flex and {b} on wgpu"
                );
            }
        }
        assert!(made > 0, "{method} was made on neither kind of action");
    }
}

/// A job of 240 steps: 40 updates after a 200-step warm-up, one episode evaluated at 0 and 240
/// steps (lavapipe runs each kernel on the CPU, and a SAVO step is hundreds of them).
fn job(method: &str, env: &str) -> JobSpec {
    let pairs = [
        ("list_len", json!(if method == "td3" { 1 } else { 2 })),
        ("total_steps", json!(240)),
        ("eval_every", json!(240)),
        ("eval_episodes", json!(1)),
        ("items", json!(200)),
    ];
    JobSpec::resolve(
        &Catalog::builtin(),
        method,
        env,
        3,
        &small_overrides(&pairs),
    )
    .unwrap()
}

/// Evaluations at the same steps, each finite.
fn complete(label: &str, curve: &[EvalRecord], against: &[EvalRecord]) {
    let steps = |c: &[EvalRecord]| c.iter().map(|r| r.step).collect::<Vec<_>>();
    assert_eq!(steps(curve), steps(against), "{label}");
    for r in curve {
        assert!(r.return_mean.is_finite(), "{label}: {r:?}");
        assert!(
            r.metrics.iter().all(|(_, v)| v.is_finite()),
            "{label}: {r:?}"
        );
    }
}

#[test]
fn every_task_family_trains_on_wgpu() {
    // TD3, the cheapest on lavapipe: SAVO's update and acting are checked above and below.
    for family in savo::env::families() {
        let env = family[0].name;
        let label = format!("td3 on {env}");
        let on_wgpu = curve_on(&job("td3", env), DeviceKind::Wgpu);
        let on_flex = curve_on(&job("td3", env), DeviceKind::Flex);
        complete(&label, &on_wgpu, &on_flex);
        // Before any update only the forward passes differ, within rounding.
        let (a, b) = (on_wgpu[0].return_mean, on_flex[0].return_mean);
        assert!(
            close(a, b),
            "{label}: the first evaluation is {a} on wgpu and {b} on flex"
        );
    }
}

/// Stopped after the warm-up on `from`, resumed on `to`: the run finishes with every
/// evaluation an uninterrupted run has, on both sides of the stop.
fn resumes_across(from: DeviceKind, to: DeviceKind) {
    let job = job("savo", "pendulum");
    let whole = curve_on(&job, DeviceKind::Flex);
    let mut first = Stopping {
        key: job.key(),
        stop_at: Some(210),
        ..Stopping::default()
    };
    let Trained::Stopped { .. } = train(&job, from, &mut first).unwrap() else {
        panic!("not stopped");
    };
    let checkpoint = Checkpoint::from_bytes(first.saved.as_ref().unwrap()).unwrap();
    let step = checkpoint.step;
    let mut second = Stopping {
        resume: Some(checkpoint),
        ..Stopping::default()
    };
    train(&job, to, &mut second).unwrap();
    let mut resumed: Vec<EvalRecord> = first.evals.into_iter().filter(|r| r.step <= step).collect();
    let before = resumed.len();
    resumed.extend(second.evals);
    let label = format!("stopped on {from}, resumed on {to}");
    complete(&label, &resumed, &whole);
    assert!(
        before > 0 && before < whole.len(),
        "{label}: evaluations on both sides of the stop"
    );
}

#[test]
fn a_checkpoint_resumes_on_the_other_device() {
    resumes_across(DeviceKind::Flex, DeviceKind::Wgpu);
    resumes_across(DeviceKind::Wgpu, DeviceKind::Flex);
}

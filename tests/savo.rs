//! SAVO: K = 1 is TD3 exactly; K > 1 runs deterministically and records its diagnostics.

mod common;

use common::{curve, small_overrides};
use savo::agent::QProbe;
use savo::catalog::Catalog;
use savo::nn::DeviceKind;
use savo::train::{EvalRecord, JobSpec, Recorder, train};
use serde_json::json;

fn job(method: &str, env: &str, k: usize, seed: u64) -> JobSpec {
    let overrides = small_overrides(&[("list_len", json!(k))]);
    JobSpec::resolve(&Catalog::builtin(), method, env, seed, &overrides).unwrap()
}

/// `td3` is its own agent (`agent/td3.rs`); SAVO with K = 1 must still be it draw for draw:
/// on continuous and discrete tasks, with every option TD3 reads, probes included.
#[test]
fn savo_with_k_1_gives_the_same_numbers_as_td3() {
    let settings: [&[(&str, serde_json::Value)]; 5] = [
        &[],
        &[("successive_data", json!("current"))],
        &[
            ("init", json!("orthogonal")),
            ("actor_final_norm", json!(true)),
        ],
        &[("noise", json!("ou")), ("ou_scale", json!("increment"))],
        &[("probe_steps", json!([300])), ("probe_grid", json!(5))],
    ];
    for env in ["pendulum", "landscape", "mine", "recsim"] {
        for pairs in settings {
            let mut overrides = small_overrides(pairs);
            overrides.insert("list_len".into(), json!(1));
            let resolve =
                |method| JobSpec::resolve(&Catalog::builtin(), method, env, 3, &overrides).unwrap();
            let run = |method| {
                let mut records = Everything::default();
                let result = train(&resolve(method), DeviceKind::Flex, &mut records);
                let trained = result.and_then(savo::train::Trained::finished).unwrap();
                (
                    common::points(&records.evals),
                    records.probes,
                    trained.param_count,
                )
            };
            let (td3, savo) = (run("td3"), run("savo"));
            assert_eq!(td3, savo, "{env} {pairs:?}");
            let probed = pairs.iter().any(|(key, _)| *key == "probe_steps");
            assert_eq!(!td3.1.is_empty(), probed, "{env} {pairs:?}: probes");
        }
    }
}

#[test]
fn savo_k_3_is_deterministic_and_records_diagnostics() {
    for method in ["savo", "savo-no-link", "ensemble", "savo-joint"] {
        let j = job(method, "landscape", 3, 1);
        let (a, b) = (curve(&j), curve(&j));
        let strip = |c: &[EvalRecord]| {
            c.iter()
                .map(|r| (r.step, r.return_mean, r.metrics.clone()))
                .collect::<Vec<_>>()
        };
        assert_eq!(strip(&a), strip(&b), "{method}: same seed, same curve");
        let last = a.last().unwrap();
        let metric = |name: &str| {
            last.metrics
                .iter()
                .find(|(n, _)| n == name)
                .map(|(_, v)| *v)
        };
        let successive = metric("successive_critic_loss");
        let linked = ["savo", "savo-no-link"].contains(&method);
        assert_eq!(successive.is_some(), linked, "{method}");
        assert!(successive.is_none_or(f64::is_finite));
        let joint = metric("joint_critic_loss");
        assert_eq!(joint.is_some(), method == "savo-joint", "{method}");
        assert!(joint.is_none_or(f64::is_finite));
        if method != "savo-joint" {
            assert!(
                metric("return_actor0").unwrap().is_finite(),
                "Fig. 4b: actor 0 alone"
            );
        }
        let shares: f64 = (0..3)
            .map(|i| metric(&format!("chosen_share_{i}")).unwrap())
            .sum();
        assert!(
            (shares - 1.0).abs() < 1e-9,
            "{method}: shares sum to {shares}"
        );
        assert!(
            metric("q_improvement").unwrap() >= 0.0,
            "the chosen action is the best by Q1"
        );
    }
}

/// Keeps every evaluation and every probe.
#[derive(Default)]
struct Everything {
    evals: Vec<EvalRecord>,
    probes: Vec<(u64, Vec<f32>, QProbe)>,
}

impl Recorder for Everything {
    fn eval(&mut self, record: EvalRecord) {
        self.evals.push(record);
    }
    fn probe(&mut self, step: u64, obs: &[f32], probe: QProbe) {
        self.probes.push((step, obs.to_vec(), probe));
    }
}

/// Keeps the probes of the landscape task.
#[derive(Default)]
struct Probes(Vec<(u64, QProbe)>);

impl Recorder for Probes {
    fn eval(&mut self, _: EvalRecord) {}
    fn probe(&mut self, step: u64, obs: &[f32], probe: QProbe) {
        assert_eq!(obs.len(), 4, "the landscape's state");
        self.0.push((step, probe));
    }
}

#[test]
fn q_landscape_probes_cover_every_critic_at_the_configured_steps() {
    let mut j = job("savo", "landscape", 3, 0);
    j.config = j
        .config
        .clone()
        .with(|c| (c.probe_steps, c.probe_grid) = (vec![250, 600], 9))
        .unwrap();
    let mut probes = Probes::default();
    train(&j, DeviceKind::Flex, &mut probes).unwrap();
    let seen: Vec<(u64, &str)> = probes
        .0
        .iter()
        .map(|(s, p)| (*s, p.critic.as_str()))
        .collect();
    // Evaluations fall at 0, 300 and 600: the first at or after 250 is 300.
    assert_eq!(
        seen,
        vec![
            (300, "q0"),
            (300, "q1"),
            (300, "q2"),
            (600, "q0"),
            (600, "q1"),
            (600, "q2")
        ]
    );
    for (_, p) in &probes.0 {
        assert_eq!((p.grid, p.dims, p.values.len()), (9, 2, 81));
        assert!(p.values.iter().all(|v| v.is_finite()));
        assert_eq!(p.baseline.is_some(), p.critic != "q0");
    }
}

#[test]
fn every_summarizer_and_conditioning_trains_deterministically() {
    let settings: [&[(&str, serde_json::Value)]; 10] = [
        &[("summarizer", json!("lstm"))],
        &[("summarizer", json!("transformer"))],
        &[("summary_pool", json!("max"))],
        &[("conditioning", json!("concat"))],
        &[("init_add", json!(true))],
        &[("init_add", json!(true)), ("init_add_scope", json!("all"))],
        &[("shared_summarizer", json!(true))],
        &[("summary_lr", json!(5e-2))],
        &[
            ("summary_lr", json!(5e-2)),
            ("shared_summarizer", json!(true)),
        ],
        &[("noise", json!("ou")), ("ou_scale", json!("increment"))],
    ];
    let default = curve(&job("savo", "pendulum", 3, 2));
    let returns = |c: &[EvalRecord]| c.iter().map(|r| r.return_mean).collect::<Vec<_>>();
    for pairs in settings {
        let mut overrides = job("savo", "pendulum", 3, 2).config.to_map();
        for (key, value) in pairs {
            overrides.insert(key.to_string(), value.clone());
        }
        overrides.insert("total_steps".into(), json!(400));
        let j = JobSpec::resolve(&Catalog::builtin(), "savo", "pendulum", 2, &overrides).unwrap();
        let (a, b) = (curve(&j), curve(&j));
        assert_eq!(returns(&a), returns(&b), "{pairs:?}");
        assert!(a.iter().all(|r| r.return_mean.is_finite()), "{pairs:?}");
        assert_ne!(
            returns(&a),
            returns(&default[..a.len()]),
            "{pairs:?} changes the agent"
        );
    }
}

/// `init_add_scope = "all"` perturbs actor 0 too; `"successive"` leaves it as drawn, so
/// actor 0 alone (`return_actor0`) is the plain one's until learning starts.
#[test]
fn init_add_scope_all_perturbs_actor_0_and_successive_leaves_it() {
    let actor0_at_0 = |pairs: &[(&str, serde_json::Value)]| {
        let mut overrides = job("savo", "landscape", 3, 4).config.to_map();
        for (key, value) in pairs {
            overrides.insert(key.to_string(), value.clone());
        }
        let j = JobSpec::resolve(&Catalog::builtin(), "savo", "landscape", 4, &overrides).unwrap();
        let first = curve(&j).remove(0);
        assert_eq!(first.step, 0);
        first
            .metrics
            .iter()
            .find(|(n, _)| n == "return_actor0")
            .unwrap()
            .1
    };
    let plain = actor0_at_0(&[]);
    let successive = actor0_at_0(&[("init_add", json!(true))]);
    let all = actor0_at_0(&[("init_add", json!(true)), ("init_add_scope", json!("all"))]);
    assert_eq!(plain, successive);
    assert_ne!(plain, all);
}

#[test]
fn a_shared_summarizer_is_one_per_kind_of_module() {
    let params = |k: usize, shared: bool| {
        let mut overrides = job("savo", "landscape", k, 0).config.to_map();
        overrides.insert("shared_summarizer".into(), json!(shared));
        overrides.insert("total_steps".into(), json!(1));
        let j = JobSpec::resolve(&Catalog::builtin(), "savo", "landscape", 0, &overrides).unwrap();
        train(&j, DeviceKind::Flex, &mut Vec::new())
            .and_then(savo::train::Trained::finished)
            .unwrap()
            .param_count
    };
    // K = 2: one successive actor and one critic, so sharing changes nothing.
    assert_eq!(params(2, true), params(2, false));
    // Going from K = 2 to 3 adds an actor and a critic, each with its own summarizer (S
    // parameters) unless shared: the difference of the two increments is 2 S.
    let two_summarizers =
        (params(3, false) - params(2, false)) - (params(3, true) - params(2, true));
    assert!(two_summarizers > 0);
    // K = 4: three summarizers per kind become one, 4 S fewer.
    assert_eq!(params(4, false) - params(4, true), 2 * two_summarizers);
}

#[test]
fn selection_epsilon_executes_random_proposals_while_exploring() {
    let mut overrides = job("savo", "landscape", 3, 5).config.to_map();
    overrides.insert("selection_epsilon".into(), json!(1.0));
    let j = JobSpec::resolve(&Catalog::builtin(), "savo", "landscape", 5, &overrides).unwrap();
    let last = curve(&j).pop().unwrap();
    // 400 acting steps after warm-up, each proposal executed with probability 1/3.
    for i in 0..3 {
        let share = last
            .metrics
            .iter()
            .find(|(n, _)| *n == format!("chosen_share_{i}"))
            .unwrap()
            .1;
        assert!((0.25..0.42).contains(&share), "proposal {i}: {share}");
    }
    let again = curve(&j).pop().unwrap();
    assert_eq!(
        (again.return_mean, again.metrics),
        (last.return_mean, last.metrics.clone()),
        "deterministic"
    );
    let err = JobSpec::resolve(
        &Catalog::builtin(),
        "savo",
        "landscape",
        0,
        &[("selection_epsilon".to_string(), json!(1.5))]
            .into_iter()
            .collect(),
    )
    .err()
    .unwrap()
    .to_string();
    assert!(
        err.contains("selection_epsilon") && err.contains("[0, 1]"),
        "{err}"
    );
}

/// `exploration_noise` shows the noise dying with its schedule: under the authors' process
/// (OU with the increment scaled by epsilon) it keeps a floor where the output-scaled one
/// shrinks with epsilon itself.
#[test]
fn the_exploration_noise_metric_follows_the_schedule() {
    let noise_of = |scale: &str| {
        let overrides = small_overrides(&[
            ("list_len", json!(3)),
            ("total_steps", json!(1800)),
            ("noise", json!("ou")),
            ("ou_scale", json!(scale)),
            ("eps_start", json!(1.0)),
            ("eps_end", json!(0.01)),
            ("eps_decay_steps", json!(800)),
        ]);
        let j = JobSpec::resolve(&Catalog::builtin(), "savo", "pendulum", 1, &overrides).unwrap();
        curve(&j)
            .iter()
            .filter_map(|r| r.metric("exploration_noise"))
            .collect::<Vec<_>>()
    };
    let (output, increment) = (noise_of("output"), noise_of("increment"));
    // Evaluations at 300 (100 exploring steps at eps near 1) .. 1800 (eps 0.01 for 800 steps).
    assert_eq!((output.len(), increment.len()), (6, 6));
    assert!(
        output[0] > 0.1 && increment[0] > 0.1,
        "{output:?} {increment:?}"
    );
    let (last_output, last_increment) = (output[5], increment[5]);
    assert!(last_output < 0.03 * output[0], "{output:?}");
    assert!(
        last_increment > 2.0 * last_output,
        "{output:?} {increment:?}"
    );
}

/// The evaluation's list diagnostics (issue 37): per index, the executed shares sum to 1, Q1's
/// bias is stored for the executed indices and the twin gap for all; SAVO evaluates its list
/// with the link ablated too, and the ablation changes what the list does.
#[test]
fn the_list_diagnostics_and_link_ablations_are_recorded() {
    for method in ["savo", "savo-no-link"] {
        let records = curve(&job(method, "landscape", 3, 2));
        let metric = |r: &EvalRecord, name: &str| r.metric(name);
        for r in &records {
            let shares: f64 = (0..3)
                .map(|i| metric(r, &format!("eval_chosen_share_{i}")).unwrap())
                .sum();
            assert!((shares - 1.0).abs() < 1e-9, "{method}: {shares}");
            for i in 0..3 {
                assert!(metric(r, &format!("twin_gap_{i}")).unwrap().is_finite());
                let executed = metric(r, &format!("eval_chosen_share_{i}")).unwrap() > 0.0;
                // Landscape episodes are one step and end in a terminal state: every executed
                // index has a bias.
                assert_eq!(
                    metric(r, &format!("q1_bias_{i}")).is_some(),
                    executed,
                    "{method} index {i}"
                );
            }
            assert_eq!(metric(r, "episode_length"), Some(1.0));
            assert_eq!(metric(r, "invalid_share_0"), None, "no invalid regions");
            assert!(metric(r, "return_min_twin").is_some_and(f64::is_finite));
            assert_eq!(metric(r, "return_valid_only"), None, "no invalid regions");
            let ablated = metric(r, "return_zeroed_link").is_some()
                && metric(r, "return_shuffled_link").is_some();
            assert_eq!(ablated, method == "savo", "{method}: only a linked list");
        }
        if method == "savo" {
            let differs = records.iter().any(|r| {
                metric(r, "return_zeroed_link") != Some(r.return_mean)
                    || metric(r, "return_shuffled_link") != Some(r.return_mean)
            });
            assert!(differs, "the ablations never changed the list's return");
        }
    }
}

/// An evaluation over one episode acts on one row, so the shuffled link has no other state's
/// list to take and keeps the row's own (it used to panic, narrowing a proposal to no rows).
#[test]
fn a_list_evaluated_over_one_episode_runs_its_link_ablations() {
    let overrides = small_overrides(&[("list_len", json!(3)), ("eval_episodes", json!(1))]);
    let records =
        curve(&JobSpec::resolve(&Catalog::builtin(), "savo", "pendulum", 0, &overrides).unwrap());
    assert_eq!(records.len(), 3);
    for r in &records {
        for variant in ["return_zeroed_link", "return_shuffled_link"] {
            assert!(
                r.metric(variant).is_some_and(f64::is_finite),
                "{variant}: {r:?}"
            );
        }
    }
}

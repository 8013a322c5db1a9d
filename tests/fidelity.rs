//! SAVO as the paper trains it (issue 10): successive critics on the proposals stored while
//! acting, where the exploration noise enters the chain, the update schedule, and the authors'
//! initialization, each an option that changes what it should and nothing else.

mod common;

use common::{agent_on, curve, items, points, small_overrides};
use savo::agent::{Acting, Agent};
use savo::catalog::Catalog;
use savo::config::Checked;
use savo::env::ActionSet;
use savo::nn::DeviceKind;
use savo::train::{EvalRecord, JobSpec, train};
use serde_json::{Value, json};
use std::sync::Arc;

const OBS: usize = 4;
const ACT: usize = 2;

fn config(pairs: &[(&str, Value)]) -> Checked {
    savo::catalog::Catalog::builtin()
        .schema()
        .resolve(&small_overrides(pairs))
        .unwrap()
}

fn make(method: &str, config: &Checked, set: Option<Arc<ActionSet>>) -> Box<dyn Agent> {
    agent_on(method, config, (OBS, ACT), set, DeviceKind::Flex).unwrap()
}

/// Five observations in [-1, 1]^4.
fn observations() -> Vec<f32> {
    (0..5 * OBS)
        .map(|i| ((i * 37 % 19) as f32 / 9.5) - 1.0)
        .collect()
}

/// Row r's stored proposal i (the layout of `StoredLayout`: K x d proposals, K items on
/// discrete tasks, the executed index).
fn proposal(extras: &[f32], width: usize, r: usize, i: usize) -> &[f32] {
    &extras[r * width + i * ACT..r * width + (i + 1) * ACT]
}

fn run(method: &str, env: &str, pairs: &[(&str, Value)]) -> Vec<EvalRecord> {
    curve(&JobSpec::resolve(&Catalog::builtin(), method, env, 3, &small_overrides(pairs)).unwrap())
}

#[test]
fn acting_stores_the_noisy_proposals_and_the_executed_index() {
    let config = config(&[("list_len", json!(3))]);
    let mut savo = make("savo", &config, None);
    let width = savo.replay_extras();
    assert_eq!(width, 3 * ACT + 1, "K x d proposals and the executed index");
    let obs = observations();
    let noisy = savo.act(&obs, Acting::Explore(1.0));
    let extras = savo.take_extras();
    assert_eq!(extras.len(), 5 * width);
    assert!(savo.take_extras().is_empty(), "taken once");
    let clean = {
        savo.act(&obs, Acting::Greedy);
        savo.take_extras()
    };
    for r in 0..5 {
        let chosen = extras[r * width + width - 1] as usize;
        assert!(chosen < 3);
        assert_eq!(
            &noisy[r * ACT..(r + 1) * ACT],
            proposal(&extras, width, r, chosen)
        );
        // Proposal 0 is actor 0's output plus its noise: the same actor as noise-free acting.
        let (a, b) = (
            proposal(&extras, width, r, 0),
            proposal(&clean, width, r, 0),
        );
        assert_ne!(a, b, "row {r}: noise was stored");
        assert!(a.iter().zip(b).all(|(x, y)| (x - y).abs() < 0.6), "row {r}");
    }
    // TD3 on a continuous task stores nothing; so does the `current` option.
    assert_eq!(make("td3", &Checked::default(), None).replay_extras(), 0);
    let current = self::config(&[
        ("list_len", json!(3)),
        ("successive_data", json!("current")),
    ]);
    assert_eq!(make("savo", &current, None).replay_extras(), 0);
}

#[test]
fn discrete_tasks_store_each_proposal_with_its_nearest_item() {
    let set = items();
    let config = config(&[("list_len", json!(3))]);
    let mut savo = make("savo", &config, Some(set.clone()));
    let width = savo.replay_extras();
    assert_eq!(width, 3 * ACT + 3 + 1);
    let obs = observations();
    let actions = savo.act(&obs, Acting::Explore(1.0));
    let extras = savo.take_extras();
    for r in 0..5 {
        let row = &extras[r * width..(r + 1) * width];
        for i in 0..3 {
            let item = row[3 * ACT + i] as usize;
            assert_eq!(item, set.nearest(proposal(&extras, width, r, i), 1)[0]);
        }
        let chosen = row[width - 1] as usize;
        let executed = row[3 * ACT + chosen] as usize;
        assert_eq!(&actions[r * ACT..(r + 1) * ACT], set.rep(executed));
    }
    // Warm-up rows: the random action taken sits at the executed index.
    let random: Vec<f32> = (0..5).flat_map(|i| set.rep(3 * i).to_vec()).collect();
    let extras = savo.warmup_extras(&random);
    for r in 0..5 {
        let row = &extras[r * width..(r + 1) * width];
        let chosen = row[width - 1] as usize;
        assert_eq!(row[3 * ACT + chosen] as usize, 3 * r);
        assert_eq!(proposal(&extras, width, r, chosen), set.rep(3 * r));
    }
    // TD3 on a discrete task stores a_0 for its surrogate Q_0.
    let td3 = make("td3", &Checked::default(), Some(set));
    assert_eq!(td3.replay_extras(), ACT + 1 + 1);
}

#[test]
fn continuous_warmup_rows_store_the_random_action_taken() {
    let config = config(&[("list_len", json!(3))]);
    let mut savo = make("savo", &config, None);
    let width = savo.replay_extras();
    let random: Vec<f32> = (0..5 * ACT).map(|i| i as f32 / 10.0 - 0.5).collect();
    let extras = savo.warmup_extras(&random);
    let mut others = 0;
    for r in 0..5 {
        let chosen = extras[r * width + width - 1] as usize;
        for i in 0..3 {
            let p = proposal(&extras, width, r, i);
            if i == chosen {
                assert_eq!(p, &random[r * ACT..(r + 1) * ACT]);
            } else {
                assert!(p.iter().all(|x| (-1.0..=1.0).contains(x)));
                others += 1;
            }
        }
    }
    assert_eq!(others, 10);
}

#[test]
fn noise_after_the_chain_moves_only_the_later_proposals() {
    let obs = observations();
    let stored = |placement: &str, scale: f64| {
        let config = config(&[
            ("list_len", json!(3)),
            ("noise_placement", json!(placement)),
        ]);
        let mut savo = make("savo", &config, None);
        savo.act(&obs, Acting::Explore(scale));
        savo.take_extras()
    };
    let width = 3 * ACT + 1;
    let (before, after) = (stored("before_next", 1.0), stored("after_chain", 1.0));
    for r in 0..5 {
        // The same draws perturb a_0 either way; the next actors saw a noisy a_0 or a clean one.
        assert_eq!(
            proposal(&before, width, r, 0),
            proposal(&after, width, r, 0)
        );
        assert_ne!(
            proposal(&before, width, r, 1),
            proposal(&after, width, r, 1)
        );
    }
    let (a, b) = (stored("before_next", 0.0), stored("after_chain", 0.0));
    assert_eq!(a, b, "without noise the two chains are one");
}

#[test]
fn stored_and_current_successive_data_differ_only_where_proposals_are_fitted() {
    let k3 = |data: &str| {
        run(
            "savo",
            "landscape",
            &[("list_len", json!(3)), ("successive_data", json!(data))],
        )
    };
    let (stored, current) = (k3("stored"), k3("current"));
    assert_ne!(points(&stored), points(&current));
    assert_eq!(points(&stored), points(&k3("stored")), "deterministic");
    // Untrained, the two agents are the same agent.
    assert_eq!(points(&stored[..1]), points(&current[..1]));
    // K = 1 on a continuous task fits no proposals: the option changes nothing.
    let td3 = |data: &str| run("td3", "pendulum", &[("successive_data", json!(data))]);
    assert_eq!(points(&td3("stored")), points(&td3("current")));
}

#[test]
fn updates_run_in_phases_of_the_configured_size() {
    for (num_envs, every, per_phase) in [(1, 1, 1), (2, 1, 2), (3, 50, 7), (2, 100, 5)] {
        let records = run(
            "td3",
            "pendulum",
            &[
                ("num_envs", json!(num_envs)),
                ("update_every", json!(every)),
                ("updates_per_phase", json!(per_phase)),
            ],
        );
        // Transitions counted from the first vector step that reaches the warm-up.
        let steps: Vec<u64> = (1..)
            .map(|i| i * num_envs as u64)
            .take_while(|s| *s <= 600 + num_envs as u64)
            .collect();
        for record in &records {
            let learning = steps
                .iter()
                .filter(|s| **s >= 200 && **s <= record.step)
                .count() as u64
                * num_envs as u64;
            let expected = learning / every * per_phase as u64;
            assert_eq!(
                record.metric("updates").expect("updates"),
                expected as f64,
                "{num_envs} copies, every {every}, {per_phase} per phase, at {}",
                record.step
            );
        }
    }
}

#[test]
fn the_authors_initialization_is_an_option_of_the_savo_family() {
    let td3 = |pairs: &[(&str, Value)]| run("td3", "pendulum", pairs);
    let default = td3(&[]);
    let orthogonal = td3(&[("init", json!("orthogonal"))]);
    assert_ne!(points(&default), points(&orthogonal));
    assert_eq!(
        points(&orthogonal),
        points(&td3(&[("init", json!("orthogonal"))]))
    );
    let norm = td3(&[("actor_final_norm", json!(true))]);
    assert_ne!(points(&default), points(&norm));
    // The LayerNorm before each actor's output layer adds a gain and a bias per unit.
    let params = |method: &str, pairs: &[(&str, Value)]| {
        let mut pairs = pairs.to_vec();
        pairs.push(("total_steps", json!(1)));
        let job = JobSpec::resolve(
            &Catalog::builtin(),
            method,
            "landscape",
            0,
            &small_overrides(&pairs),
        )
        .unwrap();
        train(&job, DeviceKind::Flex, &mut Vec::new())
            .and_then(savo::train::Trained::finished)
            .unwrap()
            .param_count
    };
    let k3 = ("list_len", json!(3));
    let normed = params("savo", &[k3.clone(), ("actor_final_norm", json!(true))]);
    assert_eq!(
        normed - params("savo", std::slice::from_ref(&k3)),
        3 * 2 * 16
    );
    let redrawn = params("savo", &[k3.clone(), ("init", json!("orthogonal"))]);
    assert_eq!(
        redrawn,
        params("savo", &[k3]),
        "same networks, other weights"
    );
    let err = JobSpec::resolve(
        &Catalog::builtin(),
        "wolpertinger",
        "landscape",
        0,
        &small_overrides(&[("init", json!("orthogonal"))]),
    )
    .err()
    .unwrap()
    .to_string();
    assert!(
        err.contains("wolpertinger") && err.contains("td3, savo"),
        "{err}"
    );
}

#[test]
fn the_epsilon_critic_follows_its_schedule() {
    let err = savo::catalog::Catalog::builtin()
        .schema()
        .resolve(&small_overrides(&[
            ("selection_epsilon", json!(0.5)),
            ("selection_eps_end", json!(0.1)),
        ]))
        .unwrap_err()
        .to_string();
    assert!(err.contains("selection_eps_decay_steps"), "{err}");
}

/// The candidate methods' `actor0` evaluation variant executes candidate 0 of the noise-free
/// act (the actor's own action, or its nearest item) and draws nothing: the act after it is
/// the act it would have been.
#[test]
fn the_candidate_methods_actor_0_alone_is_candidate_0_and_draws_nothing() {
    let set = items();
    let three = config(&[("list_len", json!(3))]);
    let obs = observations();
    for method in ["wolpertinger", "td3-sampling"] {
        for set in [None, Some(set.clone())] {
            let discrete = set.is_some();
            let mut agent = make(method, &three, set.clone());
            assert_eq!(agent.eval_variants(), ["actor0"], "{method}");
            agent.act(&obs, Acting::Greedy);
            let trace = agent.take_list_trace().expect("3 candidates are traced");
            let alone = agent.act_variant(&obs, "actor0");
            assert_eq!(alone, trace.proposals[0], "{method}, discrete {discrete}");
            let after = agent.act(&obs, Acting::Explore(1.0));
            let mut fresh = make(method, &three, set);
            fresh.act(&obs, Acting::Greedy);
            assert_eq!(
                after,
                fresh.act(&obs, Acting::Explore(1.0)),
                "{method}: a draw moved"
            );
        }
    }
    let one = config(&[("list_len", json!(1))]);
    assert!(make("wolpertinger", &one, None).eval_variants().is_empty());
}

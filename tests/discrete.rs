//! Discrete tasks: Mine World's rules, RecSim's click model and dynamics, MovieLens loading,
//! and TD3 / SAVO acting through the action set.

mod common;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use savo::catalog::Catalog;
use savo::config::{Checked, TaskVariant};

use savo::env::{
    ClickModel, DiscreteTask, ItemCatalog, Layout, MineWorld, MovieLens, RecSim, Rewards, Rules,
    UserModel,
};
use savo::nn::DeviceKind;
use savo::train::{EvalRecord, JobSpec, train};
use serde_json::{Map, Value, json};
use std::sync::Arc;

const RIGHT: usize = 0;
const DOWN: usize = 1;

fn world(cells: &[((usize, usize), usize)]) -> MineWorld {
    let mut layout = Layout([[None; 8]; 8]);
    for &((x, y), t) in cells {
        layout.0[y][x] = Some(t);
    }
    let mut w = MineWorld::new(Arc::new(Rules::new(0)), Some(layout));
    w.reset(&mut ChaCha8Rng::seed_from_u64(0), &mut [0.0; 23]);
    w
}

fn step(w: &mut MineWorld, action: usize) -> (f64, bool, bool, Vec<f32>) {
    let mut obs = vec![0.0; 23];
    let o = w.step(
        action,
        &mut ChaCha8Rng::seed_from_u64(0),
        &mut obs,
        &mut Vec::new(),
    );
    (o.reward, o.terminated, o.truncated, obs)
}

/// The action index of the first tool matching `f`.
fn tool(w: &MineWorld, f: impl Fn(&savo::env::Tool) -> bool) -> usize {
    4 + w.rules().tools.iter().position(f).unwrap()
}

#[test]
fn mine_tools_follow_the_two_layers() {
    let rules = Rules::new(3);
    assert_eq!(rules.tools.len(), 50);
    assert_eq!(rules.set.len(), 54);
    for start in 0..7 {
        assert!(
            rules
                .tools
                .iter()
                .any(|t| t.start == start && t.result.is_some()),
            "layer-0 type {start} has a transform"
        );
    }
    for start in 7..15 {
        assert!(rules.tools.contains(&savo::env::Tool {
            start,
            result: None
        }));
    }
    // Transforms go from layer 0 to layer 1, and no tool appears twice.
    for (i, t) in rules.tools.iter().enumerate() {
        if let Some(r) = t.result {
            assert!(t.start < 7 && (7..15).contains(&r), "{t:?}");
        }
        assert!(!rules.tools[i + 1..].contains(t), "{t:?} twice");
    }
    // Representations: 4 features + 5 noise dims, each column spanning [-1, 1].
    assert_eq!(rules.set.dim(), 9);
}

#[test]
fn mine_moves_are_blocked_by_walls_and_mines() {
    let mut w = world(&[((1, 0), 3)]);
    // Right: turn, but the mine blocks the step.
    let (r, ..) = step(&mut w, RIGHT);
    assert_eq!((w.pos, w.dir, r), ((0, 0), 0, 0.0));
    // Up: a wall. The agent turns and stays.
    let (r, ..) = step(&mut w, 3);
    assert_eq!((w.pos, w.dir, r), ((0, 0), 3, 0.0));
    // Down is free: one step closer to the goal, +0.1.
    let (r, _, _, obs) = step(&mut w, DOWN);
    assert_eq!(w.pos, (0, 1));
    assert!((r - 0.1).abs() < 1e-12, "{r}");
    assert_eq!(obs[1], 1.0 / 7.0);
    // Moving away from the goal costs 0.1.
    step(&mut w, RIGHT);
    let (r, ..) = step(&mut w, 2);
    assert!((r + 0.1).abs() < 1e-12, "{r}");
}

#[test]
fn mine_tools_transform_then_break_and_wrong_tools_do_nothing() {
    let mut w = world(&[((1, 0), 2)]);
    step(&mut w, RIGHT); // face the mine of type 2
    let obs = {
        let mut o = vec![0.0; 23];
        let (_, _, _, obs) = step(&mut w, RIGHT);
        o.copy_from_slice(&obs);
        o
    };
    assert_eq!(obs[7 + 2], 1.0, "the front cell's type is one-hot");
    assert_eq!(obs[3], 0.0, "the right neighbour is not empty");
    // A tool for another type: nothing happens, no reward.
    let wrong = tool(&w, |t| t.start == 5);
    let (r, ..) = step(&mut w, wrong);
    assert_eq!((w.layout.0[0][1], r), (Some(2), 0.0));
    // The transform of type 2 gives +0.1 and a layer-1 mine.
    let transform = tool(&w, |t| t.start == 2 && t.result.is_some());
    let (r, ..) = step(&mut w, transform);
    let result = w.rules().tools[transform - 4].result;
    assert_eq!(w.layout.0[0][1], result);
    assert!((r - 0.1).abs() < 1e-12);
    // Breaking it: +0.1 for the tool, +0.1 for the break; then the way is free.
    let breaker = tool(&w, |t| Some(t.start) == result && t.result.is_none());
    let (r, ..) = step(&mut w, breaker);
    assert_eq!(w.layout.0[0][1], None);
    assert!((r - 0.2).abs() < 1e-12, "{r}");
    step(&mut w, RIGHT);
    assert_eq!(w.pos, (1, 0));
}

#[test]
fn mine_goal_pays_by_time_and_episodes_end_at_the_limit() {
    let mut w = world(&[]);
    let mut rewards = Vec::new();
    let mut ended = false;
    for a in [RIGHT; 7].into_iter().chain([DOWN; 7]) {
        let (r, terminated, truncated, _) = step(&mut w, a);
        rewards.push(r);
        assert!(!truncated);
        ended = terminated;
    }
    assert!(ended, "reached (7, 7)");
    let last = *rewards.last().unwrap();
    let expected = 0.1 + 10.0 * (1.0 - 0.9 * 14.0 / 100.0);
    assert!((last - expected).abs() < 1e-9, "{last} vs {expected}");
    // Walking into the wall for 100 steps: truncated at exactly 100, never terminated.
    let mut w = world(&[]);
    for t in 1..=100 {
        let (_, terminated, truncated, _) = step(&mut w, 3);
        assert!(!terminated);
        assert_eq!(truncated, t == 100, "step {t}");
    }
}

#[test]
fn mine_layouts_are_redrawn_unless_fixed() {
    let config = Checked::default();
    let mut env = Catalog::builtin().env("mine", &config, 2).unwrap();
    let first = env.reset(1);
    let again = env.reset(1);
    assert_eq!(first, again, "same seed, same layouts");
    let others: Vec<Vec<f32>> = (2..6).map(|seed| env.reset(seed)).collect();
    assert!(
        others.iter().any(|o| *o != first),
        "other seeds, other layouts"
    );
    let fixed = with(&[("fixed_layout", json!(true))]);
    let mut a = Catalog::builtin().env("mine", &fixed, 1).unwrap();
    let mut b = Catalog::builtin().env("mine", &fixed, 1).unwrap();
    let set = a.action_set().unwrap();
    assert_eq!(set.len(), 54);
    // Same layout whatever the seed: the same first observations after the same actions.
    let (oa, ob) = (a.reset(5), b.reset(6));
    assert_eq!(oa, ob);
}

fn catalog() -> Arc<ItemCatalog> {
    Arc::new(ItemCatalog::synthetic(2000, 1.0, 15, 0))
}

#[test]
fn recsim_items_cluster_around_their_category_centres() {
    let c = catalog();
    assert_eq!((c.len(), c.dim()), (2000, 30));
    // Each embedding's largest coordinate is its centre's: +1 on axes 0..15, -1 on 15..30.
    let mut on_centre = 0;
    let mut axes = std::collections::HashSet::new();
    for i in 0..c.len() {
        let e = c.embedding(i);
        let j = (0..30)
            .max_by(|a, b| e[*a].abs().total_cmp(&e[*b].abs()))
            .unwrap();
        axes.insert(j);
        on_centre += usize::from((e[j] > 0.0) == (j < 15));
    }
    // The other 29 coordinates, N(0, 0.35^2), outgrow the centre's now and then.
    assert!(
        on_centre * 100 >= 75 * c.len(),
        "{on_centre} of {}",
        c.len()
    );
    assert_eq!(axes.len(), 30, "every category has its own axis");
    assert_eq!(c.set.dim(), 45);
}

#[test]
fn recsim_click_probabilities_follow_the_formula() {
    let softmax = UserModel {
        click_model: ClickModel::Softmax,
        score_skip: 0.5,
        interest_step: 0.3,
        episode_len: 20,
    };
    for score in [-2.0f64, 0.0, 0.5, 1.7] {
        let expected = score.exp() / (score.exp() + 0.5f64.exp());
        assert!((softmax.click_probability(score) - expected).abs() < 1e-12);
    }
    let proportional = UserModel {
        click_model: ClickModel::Proportional,
        ..softmax
    };
    for score in [-2.0f64, 0.0, 1.7] {
        let sp = (1.0 + score.exp()).ln();
        let expected = sp / (sp + 2.0);
        assert!((proportional.click_probability(score) - expected).abs() < 1e-12);
    }
    // The simulator clicks at that rate: 20000 draws at a fixed interest.
    let c = catalog();
    let mut sim = RecSim::new(
        c.clone(),
        UserModel {
            interest_step: 0.0,
            ..softmax
        },
    );
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut obs = vec![0.0; 30];
    sim.reset(&mut rng, &mut obs);
    let p = softmax.click_probability(sim.score(7));
    let n = 20_000;
    let clicks: f64 = (0..n)
        .map(|_| sim.step(7, &mut rng, &mut obs, &mut Vec::new()).reward)
        .sum();
    let rate = clicks / f64::from(n);
    assert!((rate - p).abs() < 0.015, "{rate} vs {p}");
}

#[test]
fn recsim_best_matching_items_get_more_clicks_than_random_ones() {
    let c = catalog();
    let model = UserModel {
        click_model: ClickModel::Softmax,
        score_skip: 0.0,
        interest_step: 0.3,
        episode_len: 20,
    };
    let clicks = |best: bool| {
        let mut sim = RecSim::new(c.clone(), model);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut pick = ChaCha8Rng::seed_from_u64(3);
        let mut obs = vec![0.0; 30];
        let mut total = 0.0;
        for _ in 0..200 {
            sim.reset(&mut rng, &mut obs);
            for _ in 0..20 {
                let item = if best {
                    (0..c.len())
                        .max_by(|a, b| sim.score(*a).total_cmp(&sim.score(*b)))
                        .unwrap()
                } else {
                    rand::Rng::random_range(&mut pick, 0..c.len())
                };
                total += sim.step(item, &mut rng, &mut obs, &mut Vec::new()).reward;
            }
        }
        total / 200.0
    };
    let (best, random) = (clicks(true), clicks(false));
    assert!(best > random + 3.0, "best {best} vs random {random}");
    assert!(best <= 20.0);
}

/// A tiny MovieLens set in one of the two layouts.
fn write_movielens(dir: &std::path::Path, latest: bool) {
    let genres = ["Action", "Comedy", "Drama"];
    let movies = 12;
    let mut ratings = Vec::new();
    for u in 1..=8u32 {
        for m in 1..=movies {
            if (u + m) % 3 != 0 {
                ratings.push((u, m, 1 + (u * m) % 5));
            }
        }
    }
    if latest {
        let mut text = String::from("movieId,title,genres\n");
        for m in 1..=movies {
            let g = genres[m as usize % 3];
            text += &format!("{m},\"Movie {m}, The (1999)\",{g}|Drama\n");
        }
        std::fs::write(dir.join("movies.csv"), text).unwrap();
        let mut text = String::from("userId,movieId,rating,timestamp\n");
        for (u, m, r) in &ratings {
            text += &format!("{u},{m},{r}.0,964982703\n");
        }
        std::fs::write(dir.join("ratings.csv"), text).unwrap();
    } else {
        let mut text = Vec::new();
        for m in 1..=movies {
            let flags: Vec<&str> = (0..19)
                .map(|g| if g == m as usize % 19 { "1" } else { "0" })
                .collect();
            // Latin-1 title bytes, as the real file has.
            text.extend(format!("{m}|Caf").as_bytes());
            text.push(0xe9);
            text.extend(format!(" {m}|01-Jan-1995||http://x|{}\n", flags.join("|")).as_bytes());
        }
        std::fs::write(dir.join("u.item"), text).unwrap();
        let mut text = String::new();
        for (u, m, r) in &ratings {
            text += &format!("{u}\t{m}\t{r}\t881250949\n");
        }
        std::fs::write(dir.join("u.data"), text).unwrap();
    }
}

#[test]
fn recsim_data_loads_both_movielens_layouts() {
    for latest in [false, true] {
        let dir = tempfile::tempdir().unwrap();
        write_movielens(dir.path(), latest);
        let data = MovieLens::load(dir.path()).unwrap();
        assert_eq!(data.movies(), 12);
        let catalog = data.catalog(4);
        assert_eq!(catalog.dim(), 4);
        let genre_dims = if latest { 3 } else { 19 };
        assert_eq!(catalog.set.dim(), genre_dims + 4);
        let config = with(&[
            ("data_dir", json!(dir.path().display().to_string())),
            ("factor_rank", json!(4)),
        ]);
        let mut env = Catalog::builtin().env("recsim-data", &config, 3).unwrap();
        let obs = env.reset(0);
        assert_eq!(obs.len(), 12);
        assert!(obs.iter().all(|v| v.abs() <= 1.0));
        let set = env.action_set().unwrap();
        let out = env.step(&[set.rep(0), set.rep(5), set.rep(11)].concat());
        assert!(out.reward.iter().all(|r| *r == 0.0 || *r == 1.0));
    }
}

#[test]
fn recsim_data_errors_name_the_expected_files() {
    let empty = tempfile::tempdir().unwrap();
    let config = with(&[("data_dir", json!(empty.path().display().to_string()))]);
    let err = Catalog::builtin()
        .env("recsim-data", &config, 1)
        .err()
        .unwrap()
        .to_string();
    for name in ["u.item", "u.data", "movies.csv", "ratings.csv", "ml-100k"] {
        assert!(err.contains(name), "{err}");
    }
    let err = Catalog::builtin()
        .env("recsim-data", &Checked::default(), 1)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("data_dir=PATH"), "{err}");
    // A malformed line is named by file and line.
    let dir = tempfile::tempdir().unwrap();
    write_movielens(dir.path(), true);
    let path = dir.path().join("ratings.csv");
    let text = std::fs::read_to_string(&path).unwrap() + "7,x,3.0,1\n";
    std::fs::write(&path, text).unwrap();
    let err = MovieLens::load(dir.path()).err().unwrap().to_string();
    assert!(
        err.contains("ratings.csv:") && err.contains("expected"),
        "{err}"
    );
}

fn short(method: &str, env: &str, k: usize) -> JobSpec {
    let overrides = common::overrides(&[
        ("total_steps", json!(500)),
        ("eval_every", json!(250)),
        ("warmup_steps", json!(200)),
        ("batch_size", json!(32)),
        ("eval_episodes", json!(3)),
        ("actor_hidden", json!([16, 16])),
        ("critic_hidden", json!([16, 16])),
        ("items", json!(500)),
        ("list_len", json!(k)),
    ]);
    JobSpec::resolve(&Catalog::builtin(), method, env, 4, &overrides).unwrap()
}

#[test]
fn td3_and_savo_run_deterministically_on_discrete_tasks() {
    for env in ["mine", "recsim"] {
        for (method, k) in [
            ("td3", 1),
            ("savo", 3),
            ("savo-no-link", 2),
            ("ensemble", 2),
        ] {
            let j = short(method, env, k);
            let run = || {
                let mut curve: Vec<EvalRecord> = Vec::new();
                train(&j, DeviceKind::Flex, &mut curve).unwrap();
                curve
            };
            let (a, b) = (run(), run());
            let strip = |c: &[EvalRecord]| {
                c.iter()
                    .map(|r| (r.return_mean, r.metrics.clone()))
                    .collect::<Vec<_>>()
            };
            assert_eq!(strip(&a), strip(&b), "{method} on {env}");
            let names: Vec<&str> = a[2].metrics.iter().map(|(n, _)| n.as_str()).collect();
            assert!(names.contains(&"successive_critic_loss"), "{names:?}");
        }
    }
    // Refused when the job is resolved, before anything runs.
    let err = JobSpec::resolve(&Catalog::builtin(), "savo-joint", "mine", 0, &Map::new())
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("savo-joint") && err.contains("continuous tasks only"),
        "{err}"
    );
}

#[test]
fn discrete_envs_take_item_representations_bit_for_bit() {
    let config = with(&[("items", json!(500))]);
    let env = Catalog::builtin().env("recsim", &config, 1).unwrap();
    let set = env.action_set().unwrap();
    for item in 0..set.len() {
        let rep = set.rep(item);
        let mut out = vec![0.0; rep.len()];
        env.env_actions(rep, &mut out);
        assert_eq!(out, rep, "item {item}");
        assert_eq!(set.item_of(&out), item);
    }
}

/// The authors' Mine World (`task_variant = "authors"`).
fn authors_world(seed: u64) -> MineWorld {
    let rules = Arc::new(Rules::of(0, TaskVariant::Authors));
    let mut w = MineWorld::new(rules, None).with_own_map(seed);
    w.reset(&mut ChaCha8Rng::seed_from_u64(1), &mut [0.0; 23]);
    w
}

#[test]
fn authors_mine_world_keeps_its_sites_and_start_direction_and_pays_their_rewards() {
    let rules = Rules::of(0, TaskVariant::Authors);
    assert_eq!(rules.rewards, Rewards::AUTHORS);
    // 4-dim representations: moves [1, d/3, 0, 0], tools [0, 0, start/15, result/15], scaled.
    assert_eq!((rules.set.len(), rules.set.dim()), (54, 4));
    for d in 0..4 {
        let rep = rules.set.rep(d);
        assert_eq!(rep[0], 1.0);
        assert!(
            (rep[1] - (2.0 * d as f32 / 3.0 - 1.0)).abs() < 1e-6,
            "{rep:?}"
        );
    }
    for (t, tool) in rules.tools.iter().enumerate() {
        let rep = rules.set.rep(4 + t);
        assert_eq!((rep[0], rep[1], rep[2] <= 1.0), (-1.0, -1.0, true));
        assert_eq!(
            rep[3] == 1.0,
            tool.result.is_none(),
            "breakers end at 15: {tool:?}"
        );
    }
    // Sites and direction are the copy's own; only the types change at a reset.
    let mut w = authors_world(5);
    let sites = |w: &MineWorld| w.layout.0.map(|row| row.map(|c| c.is_some()));
    let (first_sites, first_types, dir) = (sites(&w), w.layout, w.dir);
    let mut retyped = false;
    for seed in 2..6 {
        w.reset(&mut ChaCha8Rng::seed_from_u64(seed), &mut [0.0; 23]);
        assert_eq!((sites(&w), w.dir), (first_sites, dir));
        retyped |= w.layout != first_types;
    }
    assert!(retyped, "mine types are redrawn at resets");
    let others: Vec<_> = (6..12).map(|s| sites(&authors_world(s))).collect();
    assert!(
        others.iter().any(|s| *s != first_sites),
        "copies have their own maps"
    );
    // Rewards: 0.2 per cell of progress, raw coordinates in the observation.
    let mut open = MineWorld::new(Arc::new(rules), Some(Layout([[None; 8]; 8])));
    open.reset(&mut ChaCha8Rng::seed_from_u64(0), &mut [0.0; 23]);
    let (r, _, _, obs) = step(&mut open, DOWN);
    assert!((r - 0.2).abs() < 1e-12, "{r}");
    assert_eq!((obs[0], obs[1], obs[2]), (0.0, 1.0, 1.0));
    let mut last = 0.0;
    for a in [DOWN; 6].into_iter().chain([RIGHT; 7]) {
        last = step(&mut open, a).0;
    }
    let expected = 0.2 + 30.0 * (1.0 - 0.9 * 14.0 / 100.0);
    assert!((last - expected).abs() < 1e-9, "{last} vs {expected}");
}

#[test]
fn authors_mine_tools_pay_a_twentieth() {
    let rules = Arc::new(Rules::of(0, TaskVariant::Authors));
    let mut layout = Layout([[None; 8]; 8]);
    layout.0[0][1] = Some(2);
    let mut w = MineWorld::new(rules, Some(layout));
    w.reset(&mut ChaCha8Rng::seed_from_u64(0), &mut [0.0; 23]);
    step(&mut w, RIGHT);
    let transform = tool(&w, |t| t.start == 2 && t.result.is_some());
    assert!((step(&mut w, transform).0 - 0.05).abs() < 1e-12);
    let result = w.layout.0[0][1];
    let breaker = tool(&w, |t| Some(t.start) == result && t.result.is_none());
    assert!((step(&mut w, breaker).0 - 0.1).abs() < 1e-12);
}

#[test]
fn authors_recsim_users_spend_a_time_budget() {
    let catalog = Arc::new(ItemCatalog::synthetic_authors(300, 1.0, 5, 0));
    assert_eq!(catalog.set.dim(), 35);
    // The true embeddings are min-max scaled per column.
    for axis in 0..30 {
        let column = (0..300).map(|i| catalog.embedding(i)[axis]);
        let (lo, hi) = column.fold((f32::MAX, f32::MIN), |(l, h), v| (l.min(v), h.max(v)));
        assert_eq!((lo, hi), (-1.0, 1.0), "axis {axis}");
    }
    let model = UserModel {
        click_model: ClickModel::Softmax,
        score_skip: 0.0,
        interest_step: 0.3,
        episode_len: 1000,
    };
    let mut user = RecSim::new(catalog.clone(), model).with_budgeted_user(3);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut obs = vec![0.0; 30];
    user.reset(&mut rng, &mut obs);
    let initial = user.budgeted.clone().unwrap();
    assert_eq!(obs, initial.initial, "the copy's own initial user");
    assert!(initial.initial[0] > 0.0, "drawn around centre 0");
    let (mut clicks, mut steps) = (0, 0);
    loop {
        let item = steps % 300;
        let before = user.budgeted.clone().unwrap();
        let d: f64 = user.score(item);
        let s = if d < 0.0 { d - 1.5 } else { d };
        let s = s.max(0.0) + (-s.abs()).exp().ln_1p();
        let mut metrics = Vec::new();
        let o = user.step(item, &mut rng, &mut obs, &mut metrics);
        steps += 1;
        assert!(
            (metrics[0] - s / (s + 2.0)).abs() < 1e-12,
            "click probability"
        );
        let after = user.budgeted.clone().unwrap();
        let expected = if o.reward > 0.0 {
            clicks += 1;
            let spent = before.budget.min(4.0);
            before.budget - spent + before.alpha * spent * f64::from(catalog.quality(item).unwrap())
        } else {
            before.budget - 0.5
        };
        assert!((after.budget - expected).abs() < 1e-9, "step {steps}");
        assert_eq!(o.terminated, after.budget <= 0.0);
        assert!(!o.truncated);
        if o.terminated {
            break;
        }
        assert!(steps < 1000, "the budget runs out");
    }
    // A reset restores the initial interest and budget.
    user.reset(&mut rng, &mut obs);
    assert_eq!(obs, initial.initial);
    assert_eq!(user.budgeted.as_ref().unwrap().budget, 20.0);
    eprintln!("{clicks} clicks in {steps} steps");
}

#[test]
fn the_authors_variant_runs_end_to_end_and_is_refused_on_movielens() {
    for env_name in ["mine", "recsim"] {
        let mut job = short("td3", env_name, 1);
        job.config = job
            .config
            .clone()
            .with(|c| drop(c.declared.insert("task_variant".into(), json!("authors"))))
            .unwrap();
        let mut records = Vec::new();
        train(&job, DeviceKind::Flex, &mut records).unwrap();
        assert!(
            records.iter().all(|r| r.return_mean.is_finite()),
            "{env_name}"
        );
    }
    let config = with(&[("task_variant", json!("authors"))]);
    let err = Catalog::builtin()
        .env("recsim-data", &config, 1)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("synthetic"), "{err}");
}

/// The defaults with `pairs` over them, checked as a sweep file's are.
fn with(pairs: &[(&str, Value)]) -> Checked {
    savo::catalog::Catalog::builtin()
        .schema()
        .resolve(&common::overrides(pairs))
        .unwrap()
}

/// `shared_map`: the authors' vector env builds every copy from one seed, so all copies start
/// in one map (the same direction and open neighbours); by default each copy has its own.
#[test]
fn the_authors_mine_copies_share_one_map_with_shared_map() {
    let starts = |shared: bool| {
        let config = with(&[
            ("task_variant", json!("authors")),
            ("shared_map", json!(shared)),
        ]);
        let mut env = Catalog::builtin().env("mine", &config, 20).unwrap();
        let obs = env.reset(3);
        let d = obs.len() / 20;
        (0..20)
            .map(|i| obs[i * d + 2..i * d + 7].to_vec())
            .collect::<Vec<_>>()
    };
    let shared = starts(true);
    assert!(shared.iter().all(|s| *s == shared[0]), "{shared:?}");
    let own = starts(false);
    assert!(own.iter().any(|s| *s != own[0]), "{own:?}");
    let err = Catalog::builtin()
        .env("mine", &with(&[("shared_map", json!(true))]), 1)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("task_variant"), "{err}");
}

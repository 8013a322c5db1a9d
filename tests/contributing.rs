//! CONTRIBUTING.md's worked example: a method and a task added from outside the crate, each as
//! one item and one registration line, then run through the whole command line. The marked
//! regions below are what CONTRIBUTING.md shows; a test keeps the two equal.

mod common;

use common::query;
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use savo::agent::{Acting, Agent, AgentEntry};
use savo::catalog::Catalog;
use savo::checkpoint::{CheckpointError, Persist, Snapshot};
use savo::config::{Key, check, params};
use savo::env::{BoxSpace, EnvCopy, EnvEntry, Outcome, Vectorized};
use savo::metrics::{Metric, Writes};
use savo::replay::Batch;
use serde_json::json;
use std::path::Path;

// [contributing:method]
/// Acts with the middle of the action space, moved by `centre_offset`, whatever it observes;
/// while training, plus uniform noise of half-width `centre_noise`.
struct Centre {
    obs_dim: usize,
    act_dim: usize,
    params: CentreParams,
    rng: ChaCha8Rng,
    /// The sum of |noise| over the coordinates acted since the last evaluation, and their count.
    spread: (f64, usize),
}

/// Saves what later actions and metrics depend on: the noise's generator and the spread.
impl Persist for Centre {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.value(&mut self.rng)?;
        snapshot.value(&mut self.spread)
    }
}

impl Agent for Centre {
    fn act(&mut self, obs: &[f32], acting: Acting) -> Vec<f32> {
        let rows = obs.len() / self.obs_dim;
        let (offset, width) = (self.params.centre_offset, self.params.centre_noise);
        (0..rows * self.act_dim)
            .map(|_| {
                if !acting.exploring() {
                    return offset as f32;
                }
                let noise = self.rng.random_range(-width..=width);
                self.spread = (self.spread.0 + noise.abs(), self.spread.1 + 1);
                (offset + noise).clamp(-1.0, 1.0) as f32
            })
            .collect()
    }
    fn observe(&mut self, _: &[bool]) {}
    fn update(&mut self, _: &Batch) {}
    fn diagnostics(&mut self) -> Vec<(String, f64)> {
        let (sum, count) = std::mem::take(&mut self.spread);
        (count > 0)
            .then(|| SPREAD.value(sum / count as f64))
            .into_iter()
            .collect()
    }
    fn param_count(&self) -> usize {
        0
    }
}

params! {
    /// The method's own hyperparameters, each declared once: name, type, default, check and
    /// meaning. `CentreParams::of(config)` reads them as this struct.
    struct CentreParams {
        centre_offset: f64 = 0.0, |value| match value.as_f64() {
            Some(x) if (-1.0..=1.0).contains(&x) => Ok(()),
            _ => Err("must be a number in [-1, 1]".into()),
        }, "`centre`: where in [-1, 1] it acts";
        centre_noise: f64 = 0.0, check::unit,
            "`centre`: the half-width of its uniform exploration noise";
    }
}

/// The method's own metric: its entry lists it, and the metric reference names `centre` as
/// its writer.
const SPREAD: Metric = Metric::single(
    "centre_spread",
    "action units",
    "`centre`: mean |noise| of the training actions since the previous evaluation",
);

const CENTRE: AgentEntry = AgentEntry {
    name: "centre",
    summary: "the middle of the action space (or `centre_offset`), always",
    docs: "",
    discrete: false,
    authors_init: false,
    keys: &[CentreParams::KEYS],
    shared_keys: &[],
    metrics: &[&[Writes::always(SPREAD)]],
    validate: |_, _| Ok(()),
    make: |context| {
        Box::new(Centre {
            obs_dim: context.obs_dim,
            act_dim: context.act_dim,
            params: CentreParams::of(context.config),
            rng: ChaCha8Rng::seed_from_u64(context.seed),
            spread: (0.0, 0),
        })
    },
};
// [/contributing:method]

// [contributing:env]
/// A one-step task: observe x ~ U(-1, 1), act a, be paid -(a - x - `line_shift`)^2.
#[derive(Clone)]
struct Line {
    x: f32,
    shift: f32,
}

impl Persist for Line {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.value(&mut self.x)
    }
}

impl EnvCopy for Line {
    fn observation_space(&self) -> BoxSpace {
        BoxSpace::uniform(1, -1.0, 1.0)
    }
    fn action_space(&self) -> BoxSpace {
        BoxSpace::uniform(1, -1.0, 1.0)
    }
    fn reset(&mut self, rng: &mut ChaCha8Rng, obs: &mut [f32]) {
        self.x = rng.random_range(-1.0..1.0);
        obs[0] = self.x;
    }
    fn step(
        &mut self,
        a: &[f32],
        _: &mut ChaCha8Rng,
        obs: &mut [f32],
        _: &mut Vec<f64>,
    ) -> Outcome {
        obs[0] = self.x;
        Outcome {
            reward: -f64::from((a[0] - self.x - self.shift).powi(2)),
            terminated: true,
            truncated: false,
        }
    }
}

params! {
    /// The task's own hyperparameter, declared as a method's are.
    struct LineParams {
        line_shift: f64 = 0.0, check::finite, "`line`: how far the best action lies from x";
    }
}

const LINE: EnvEntry = EnvEntry {
    name: "line",
    discrete: false,
    docs: "",
    summary: "one step: observe x, be paid -(a - x - line_shift)^2",
    defaults: Vec::new,
    episode_limit: |_| 1,
    keys: &[LineParams::KEYS],
    metrics: &[],
    make: |config, n| {
        let line = Line {
            x: 0.0,
            shift: LineParams::of(config).line_shift as f32,
        };
        Ok(Box::new(Vectorized::new(vec![line; n])))
    },
};
// [/contributing:env]

#[test]
fn a_method_and_a_task_added_outside_the_crate_run_through_the_command_line() {
    // [contributing:register]
    let catalog = Catalog::builder()
        .method(CENTRE)
        .task(LINE)
        .build()
        .unwrap();
    // [/contributing:register]
    let taken = Catalog::builder()
        .method(CENTRE)
        .method(CENTRE)
        .build()
        .unwrap_err()
        .to_string();
    assert!(taken.contains("exists already"), "{taken}");
    const GAMMA: &[Key] = &[Key {
        name: "gamma",
        ..CentreParams::KEYS[0]
    }];
    let clash = AgentEntry {
        name: "other",
        keys: &[GAMMA],
        ..CENTRE
    };
    let taken = Catalog::builder()
        .method(clash)
        .build()
        .unwrap_err()
        .to_string();
    assert!(
        taken.contains("`gamma`, which is a hyperparameter already"),
        "{taken}"
    );
    // The built-in catalog knows neither.
    assert!(Catalog::builtin().method("centre").is_err());

    let dir = tempfile::tempdir().unwrap();
    let (sweep, db) = (dir.path().join("line.toml"), dir.path().join("r.sqlite"));
    std::fs::write(
        &sweep,
        r#"
[sweep]
name = "line"
methods = ["centre", "td3"]
envs = ["line", "pendulum"]
seeds = 2

[defaults]
total_steps = 600
eval_every = 300
warmup_steps = 200
batch_size = 32
eval_episodes = 400
actor_hidden = [16]
critic_hidden = [16]

[[include]]
method = "centre"
env = "line"
centre_offset = 0.5
centre_noise = 0.2
line_shift = [0.0, 0.5]
"#,
    )
    .unwrap();
    let run = |args: &[&Path]| {
        let mut all = vec![Path::new("savo-sweep"), Path::new("--db"), &db];
        all.extend_from_slice(args);
        let code = savo::cli::run_args(&catalog, all);
        format!("{code:?}")
    };
    let success = format!("{:?}", std::process::ExitCode::SUCCESS);
    assert_eq!(run(&[Path::new("run"), &sweep]), success);
    let done: i64 = query(&db, "SELECT COUNT(*) FROM jobs WHERE status = 'done'");
    assert_eq!(
        done, 12,
        "both methods on both tasks, and the include's 2 x 2 jobs"
    );
    // Always a = c: the return is -E[(c - x - shift)^2] = -((c - shift)^2 + 1/3), over 400
    // one-step episodes (std about 0.015).
    let centre = |offset: &str, shift: &str| -> f64 {
        query(
            &db,
            &format!(
                "SELECT AVG(return_mean) FROM final_evals WHERE method = 'centre' AND env = \
                 'line' AND json_extract(config, '$.centre_offset') = {offset} AND \
                 json_extract(config, '$.line_shift') = {shift}"
            ),
        )
    };
    for (offset, shift, expected) in [
        ("0.0", "0.0", -1.0 / 3.0),
        ("0.5", "0.0", -0.25 - 1.0 / 3.0),
        ("0.5", "0.5", -1.0 / 3.0),
    ] {
        let measured = centre(offset, shift);
        assert!(
            (measured - expected).abs() < 0.06,
            "centre_offset {offset}, line_shift {shift}: {measured} against {expected}"
        );
    }
    // Its metric is stored: |U(-0.2, 0.2)| averages 0.1 (std about 0.004 over 300 actions),
    // and no noise spreads nothing.
    let spread = |noise: &str| -> f64 {
        query(
            &db,
            &format!(
                "SELECT AVG(value) FROM eval_metrics JOIN jobs USING (job_key) WHERE name = \
                 'centre_spread' AND step > 0 AND json_extract(config, '$.centre_noise') = {noise}"
            ),
        )
    };
    assert!(
        (spread("0.2") - 0.1).abs() < 0.02,
        "centre_spread {}",
        spread("0.2")
    );
    assert_eq!(spread("0.0"), 0.0, "centre_spread without noise");
    // Its keys and its metric are listed with the built-in ones, its metric as its own.
    let keys = catalog.schema();
    assert!(keys.key("centre_noise").is_some() && keys.key("line_shift").is_some());
    let listed = catalog.metrics();
    let (_, writers) = listed
        .iter()
        .find(|(m, _)| m.name == "centre_spread")
        .unwrap();
    assert_eq!(writers, "`centre`");
    assert_eq!(catalog.metric("centre_spread"), Some(SPREAD));
    // A value out of its declared range is refused, naming the key.
    let overrides = [("centre_offset".to_string(), json!(2.0))]
        .into_iter()
        .collect();
    let bad = savo::train::JobSpec::resolve(&catalog, "centre", "line", 0, &overrides)
        .err()
        .unwrap()
        .to_string();
    assert!(
        bad.contains("centre_offset") && bad.contains("[-1, 1]"),
        "{bad}"
    );
    let figures = dir.path().join("figures");
    assert_eq!(
        run(&[Path::new("report"), Path::new("--out"), &figures]),
        success
    );
    assert!(figures.join("learning_curves_line.svg").exists());
}

/// The text between `// [contributing:NAME]` and `// [/contributing:NAME]`, without the
/// indentation its first line has.
fn region<'a>(source: &'a str, name: &str) -> Vec<&'a str> {
    let (open, close) = (
        format!("// [contributing:{name}]"),
        format!("// [/contributing:{name}]"),
    );
    let lines: Vec<&str> = source.lines().collect();
    let start = lines.iter().position(|l| l.trim() == open).unwrap() + 1;
    let end = lines.iter().position(|l| l.trim() == close).unwrap();
    let indent = lines[start].len() - lines[start].trim_start().len();
    lines[start..end]
        .iter()
        .map(|l| l.get(indent..).unwrap_or(""))
        .collect()
}

#[test]
fn contributing_md_shows_this_files_example() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let guide = std::fs::read_to_string(root.join("CONTRIBUTING.md")).unwrap();
    let source = std::fs::read_to_string(root.join("tests/contributing.rs")).unwrap();
    for name in ["method", "env", "register"] {
        let block = region(&source, name).join("\n");
        assert!(
            guide.contains(&block),
            "CONTRIBUTING.md's `{name}` block differs from tests/contributing.rs:\n{block}"
        );
    }
}

//! Mine World (the paper's appendix B.1, SPEC section 3): reach the far corner of an 8x8 grid
//! through mines that must be transformed by the right tools and then broken.
//!
//! 54 actions: 4 moves (right, down, left, up: turn, then step if the front cell is empty or
//! the goal) and 50 tools. Mine types form two layers (0-6, 7-14); every layer-0 type has a
//! tool turning it into a layer-1 type, every layer-1 type a tool breaking it, and 35 more
//! layer-0 -> layer-1 tools are drawn without replacement. A tool acts on the front cell only
//! if its start type matches. The tools and the action representations are fixed by
//! `task_seed`; the layout is drawn anew at each reset (or once, with `fixed_layout`).
//!
//! `task_variant = "authors"` is the authors' code (`large_rl/envs/mining/`): goal 30 (1 - 0.9 t
//! / 100), step 0.2 per cell of Manhattan progress, 0.05 per correct tool and 0.05 more per
//! break; each copy keeps its mine sites and start direction (drawn once, from `task_seed` and
//! the copy's index) and redraws only the mines' types at each reset; 4-dim representations,
//! moves [1, d/3, 0, 0] and tools [0, 0, start/15, result/15] (a break's result is 15), min-max
//! scaled, without noise; observations unnormalized (x, y in 0..7, direction in 0..3). Their
//! code builds every copy from one seed (a late-binding closure in `create_vector_environment`,
//! `wrapper_multienvs.py`), so its copies share one map: `shared_map = true` runs that; by
//! default each copy has its own.

use super::discrete::{DiscreteTask, TaskParams, vectorize};
use super::vectorized::Outcome;
use super::{ActionSet, EnvEntry, copy_seed};
use crate::checkpoint::{CheckpointError, Persist, Snapshot};
use crate::config::{TaskVariant, check, params};
use crate::metrics;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::sync::Arc;

params! {
    /// Mine World's own options, beside the discrete tasks' `TaskParams`.
    pub struct MineParams {
        fixed_layout: bool = false, check::type_only,
            "`mine`: one layout (drawn from `task_seed`) for every episode";
        shared_map: bool = false, check::type_only,
            "`mine` with `task_variant = \"authors\"`: every copy, training and evaluation, keeps one map's mine sites and start direction (copy 0's), redrawing only mine types at each reset, as the authors' vector env builds all copies from one seed (`large_rl/envs/mining/wrapper_multienvs.py`); false: each copy its own map";
    }
}

/// The family's one task.
pub(super) const ENTRIES: &[EnvEntry] = &[ENTRY];

const ENTRY: EnvEntry = EnvEntry {
    name: "mine",
    discrete: true,
    docs: "environments/mine.md",
    summary: "Mine World: 8x8 grid, 15 mine types in two layers, 54 actions (4 moves, 50 tools)",
    defaults: || {
        vec![
            ("warmup_steps", json!(1000)),
            ("eval_episodes", json!(20)),
            // Noise of 0.1 on the 9-dim representations almost never changes the nearest of
            // the 54 items, so TD3 would not explore (measured: return 0.02 after 20K steps,
            // against 8.5 to 10 with 0.4).
            ("expl_noise", json!(0.4)),
            // The paper's table (appendix E) for Mine World.
            ("actor_hidden", json!([128, 64, 64, 32])),
            ("critic_hidden", json!([128, 128])),
        ]
    },
    episode_limit: |_| TIME_LIMIT,
    keys: &[TaskParams::KEYS, MineParams::KEYS],
    metrics: &[metrics::Writes::always(metrics::SUCCESS)],
    make: |config, n| {
        let TaskParams {
            task_seed: seed,
            task_variant: variant,
        } = TaskParams::of(config);
        let MineParams {
            fixed_layout,
            shared_map,
        } = MineParams::of(config);
        if shared_map && variant != TaskVariant::Authors {
            return Err(super::EnvError::Invalid {
                env: "mine".into(),
                message:
                    "`shared_map` is the authors' variant's (set `task_variant = \"authors\"`; \
                          the paper's variant has `fixed_layout`)"
                        .into(),
            });
        }
        let rules = Arc::new(Rules::of(seed, variant));
        let layout = fixed_layout.then(|| Layout::draw(&mut ChaCha8Rng::seed_from_u64(seed)));
        let copies = (0..n)
            .map(|i| {
                let world = MineWorld::new(rules.clone(), layout);
                match variant {
                    TaskVariant::Paper => world,
                    TaskVariant::Authors => {
                        world.with_own_map(copy_seed(seed, if shared_map { 0 } else { i }))
                    }
                }
            })
            .collect();
        let top = match variant {
            TaskVariant::Paper => 1.0,
            TaskVariant::Authors => (SIZE - 1) as f32,
        };
        Ok(Box::new(vectorize(copies, rules.set.clone(), 0.0, top)))
    },
};

pub const SIZE: usize = 8;
pub const TYPES: usize = 15;
/// Types 0..LAYER are layer 0 (need a transform); LAYER..TYPES are layer 1 (can be broken).
pub const LAYER: usize = 7;
pub const TOOLS: usize = 50;
pub const MOVES: usize = 4;
pub const ACTIONS: usize = MOVES + TOOLS;
pub const MINE_PROBABILITY: f64 = 0.7;
pub const TIME_LIMIT: usize = 100;
pub const GOAL: (usize, usize) = (SIZE - 1, SIZE - 1);
/// x, y, direction, 4 neighbour flags, one-hot of the front cell over the types + "none".
pub const OBS_DIM: usize = 8 + TYPES;
const NOISE_DIMS: usize = 5;
/// Right, down, left, up.
const STEPS: [(i32, i32); 4] = [(1, 0), (0, 1), (-1, 0), (0, -1)];

/// A tool turns mines of type `start` into `result`, or breaks them (`None`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tool {
    pub start: usize,
    pub result: Option<usize>,
}

/// What a step pays.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rewards {
    /// At the goal, times (1 - 0.9 t / TIME_LIMIT).
    pub goal: f64,
    /// Per cell of progress towards the goal (Manhattan), negative when moving away.
    pub step: f64,
    /// A tool applied to a mine of its start type.
    pub tool: f64,
    /// On top of `tool` when the tool breaks the mine.
    pub bonus: f64,
}

impl Rewards {
    pub const PAPER: Rewards = Rewards {
        goal: 10.0,
        step: 0.1,
        tool: 0.1,
        bonus: 0.1,
    };
    pub const AUTHORS: Rewards = Rewards {
        goal: 30.0,
        step: 0.2,
        tool: 0.05,
        bonus: 0.05,
    };
}

/// The tools, the action set and the rewards of one Mine World.
#[derive(Debug)]
pub struct Rules {
    pub tools: Vec<Tool>,
    pub set: Arc<ActionSet>,
    pub rewards: Rewards,
    pub variant: TaskVariant,
}

impl Rules {
    /// The paper's Mine World.
    pub fn new(task_seed: u64) -> Self {
        Self::of(task_seed, TaskVariant::Paper)
    }

    pub fn of(task_seed: u64, variant: TaskVariant) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(task_seed);
        rng.set_stream(1);
        let mut tools: Vec<Tool> = (0..LAYER)
            .map(|start| Tool {
                start,
                result: Some(rng.random_range(LAYER..TYPES)),
            })
            .collect();
        tools.extend((LAYER..TYPES).map(|start| Tool {
            start,
            result: None,
        }));
        let mut more: Vec<Tool> = (0..LAYER)
            .flat_map(|start| {
                (LAYER..TYPES).map(move |r| Tool {
                    start,
                    result: Some(r),
                })
            })
            .filter(|t| !tools.contains(t))
            .collect();
        more.shuffle(&mut rng);
        tools.extend(more.into_iter().take(TOOLS - tools.len()));
        if variant == TaskVariant::Authors {
            return Self::authors(tools);
        }
        // [category, direction, tool start type, tool result] + fixed per-action noise.
        let mut features = Vec::with_capacity(ACTIONS * (4 + NOISE_DIMS));
        for a in 0..ACTIONS {
            let row = match a.checked_sub(MOVES) {
                None => [0.0, a as f32, -1.0, -1.0],
                Some(t) => {
                    let tool = tools[t];
                    let result = tool.result.unwrap_or(TYPES) as f32;
                    [1.0, -1.0, tool.start as f32, result]
                }
            };
            features.extend(row);
            features.extend((0..NOISE_DIMS).map(|_| rng.sample::<f32, _>(StandardNormal)));
        }
        Self {
            tools,
            set: Arc::new(ActionSet::min_max_scaled(features, 4 + NOISE_DIMS)),
            rewards: Rewards::PAPER,
            variant,
        }
    }

    /// The authors' representations (`mw_action_id`, `mw_embedding_perfect`): moves
    /// [1, d/3, 0, 0], tools [0, 0, start/15, result/15], no noise, min-max scaled.
    fn authors(tools: Vec<Tool>) -> Self {
        let types = TYPES as f32;
        let features = (0..ACTIONS)
            .flat_map(|a| match a.checked_sub(MOVES) {
                None => [1.0, a as f32 / 3.0, 0.0, 0.0],
                Some(t) => {
                    let tool = tools[t];
                    let result = tool.result.unwrap_or(TYPES) as f32;
                    [0.0, 0.0, tool.start as f32 / types, result / types]
                }
            })
            .collect();
        Self {
            tools,
            set: Arc::new(ActionSet::min_max_scaled(features, 4)),
            rewards: Rewards::AUTHORS,
            variant: TaskVariant::Authors,
        }
    }
}

/// Mine types per cell (`None`: empty); the start and the goal are always empty.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Layout(pub [[Option<usize>; SIZE]; SIZE]);

impl Layout {
    pub fn draw(rng: &mut ChaCha8Rng) -> Self {
        let mut cells = [[None; SIZE]; SIZE];
        for (y, row) in cells.iter_mut().enumerate() {
            for (x, cell) in row.iter_mut().enumerate() {
                let free = (x, y) == (0, 0) || (x, y) == GOAL;
                if !free && rng.random_bool(MINE_PROBABILITY) {
                    *cell = Some(rng.random_range(0..TYPES));
                }
            }
        }
        Self(cells)
    }

    /// The same mine sites with every type drawn anew (the authors' reset).
    fn retyped(&self, rng: &mut ChaCha8Rng) -> Self {
        let mut cells = self.0;
        for cell in cells.iter_mut().flatten().filter(|c| c.is_some()) {
            *cell = Some(rng.random_range(0..TYPES));
        }
        Self(cells)
    }

    fn mine(&self, (x, y): (usize, usize)) -> Option<usize> {
        self.0[y][x]
    }
}

/// One copy: the layout, the agent's cell and direction, the time.
#[derive(Debug, Clone)]
pub struct MineWorld {
    rules: Arc<Rules>,
    fixed: Option<Layout>,
    /// The authors' variant: this copy's mine sites and start direction, kept across resets.
    own_map: Option<(Layout, usize)>,
    pub layout: Layout,
    pub pos: (usize, usize),
    /// Index into right, down, left, up.
    pub dir: usize,
    pub t: usize,
}

impl MineWorld {
    pub fn new(rules: Arc<Rules>, fixed: Option<Layout>) -> Self {
        Self {
            rules,
            fixed,
            own_map: None,
            layout: fixed.unwrap_or(Layout([[None; SIZE]; SIZE])),
            pos: (0, 0),
            dir: 0,
            t: 0,
        }
    }

    /// This copy with mine sites and a start direction of its own, drawn from `seed` (the
    /// authors' variant); resets redraw only the types.
    pub fn with_own_map(mut self, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(3);
        let sites = Layout::draw(&mut rng);
        self.own_map = Some((sites, rng.random_range(0..4)));
        self
    }

    pub fn rules(&self) -> &Rules {
        &self.rules
    }

    /// The cell one step in direction `dir`, if inside the grid.
    fn neighbour(&self, dir: usize) -> Option<(usize, usize)> {
        let (dx, dy) = STEPS[dir];
        let (x, y) = (self.pos.0 as i32 + dx, self.pos.1 as i32 + dy);
        let inside = (0..SIZE as i32).contains(&x) && (0..SIZE as i32).contains(&y);
        inside.then_some((x as usize, y as usize))
    }

    fn observe(&self, obs: &mut [f32]) {
        obs.fill(0.0);
        // The paper's observation is min-max normalized, the authors' raw.
        let (top, turns) = match self.rules.variant {
            TaskVariant::Paper => ((SIZE - 1) as f32, 3.0),
            TaskVariant::Authors => (1.0, 1.0),
        };
        obs[0] = self.pos.0 as f32 / top;
        obs[1] = self.pos.1 as f32 / top;
        obs[2] = self.dir as f32 / turns;
        for dir in 0..4 {
            let open = self
                .neighbour(dir)
                .is_some_and(|c| self.layout.mine(c).is_none());
            obs[3 + dir] = f32::from(u8::from(open));
        }
        let front = self.neighbour(self.dir).and_then(|c| self.layout.mine(c));
        obs[7 + front.unwrap_or(TYPES)] = 1.0;
    }
}

fn manhattan((x, y): (usize, usize)) -> f64 {
    ((GOAL.0 - x) + (GOAL.1 - y)) as f64
}

/// The rules are shared and fixed; the episode is the layout, the agent and the time.
impl Persist for MineWorld {
    fn persist(&mut self, snapshot: &mut Snapshot) -> Result<(), CheckpointError> {
        snapshot.value(&mut self.own_map)?;
        snapshot.value(&mut self.layout)?;
        snapshot.value(&mut self.pos)?;
        snapshot.value(&mut self.dir)?;
        snapshot.value(&mut self.t)
    }
}

impl DiscreteTask for MineWorld {
    const METRICS: &'static [&'static str] = &[metrics::SUCCESS.name];
    const SUMMED: &'static [&'static str] = &[metrics::SUCCESS.name];

    fn obs_dim(&self) -> usize {
        OBS_DIM
    }

    fn reset(&mut self, rng: &mut ChaCha8Rng, obs: &mut [f32]) {
        (self.layout, self.dir) = match (self.fixed, &self.own_map) {
            (Some(fixed), own) => (fixed, own.map_or(0, |(_, dir)| dir)),
            (None, Some((sites, dir))) => (sites.retyped(rng), *dir),
            (None, None) => (Layout::draw(rng), 0),
        };
        self.pos = (0, 0);
        self.t = 0;
        self.observe(obs);
    }

    fn step(
        &mut self,
        item: usize,
        _rng: &mut ChaCha8Rng,
        obs: &mut [f32],
        metrics: &mut Vec<f64>,
    ) -> Outcome {
        self.t += 1;
        let pays = self.rules.rewards;
        let mut reward = 0.0;
        if item < MOVES {
            self.dir = item;
            if let Some(cell) = self.neighbour(item)
                && self.layout.mine(cell).is_none()
            {
                reward += pays.step * (manhattan(self.pos) - manhattan(cell));
                self.pos = cell;
            }
        } else {
            let tool = self.rules.tools[item - MOVES];
            if let Some((x, y)) = self.neighbour(self.dir)
                && self.layout.0[y][x] == Some(tool.start)
            {
                reward += pays.tool;
                self.layout.0[y][x] = tool.result;
                if tool.result.is_none() {
                    reward += pays.bonus;
                }
            }
        }
        let terminated = self.pos == GOAL;
        if terminated {
            reward += pays.goal * (1.0 - 0.9 * self.t as f64 / TIME_LIMIT as f64);
        }
        metrics.push(f64::from(u8::from(terminated)));
        self.observe(obs);
        Outcome {
            reward,
            terminated,
            truncated: !terminated && self.t >= TIME_LIMIT,
        }
    }
}

//! Sweep files: a TOML grid over method x env x seed x any hyperparameter, expanded to jobs.
//!
//! ```toml
//! [sweep]
//! name = "demo"
//! methods = ["td3", "savo"]
//! envs = ["pendulum"]
//! seeds = 3                   # or a list: [0, 1, 2]
//!
//! [defaults]                  # every job; a list is a grid axis
//! total_steps = 20000
//! critic_lr = [3e-4, 1e-3]
//!
//! [env.pendulum]              # jobs on one env (over defaults)
//! [method.savo]               # jobs of one method (over env and defaults)
//! list_len = [3, 5]
//!
//! [[include]]                 # extra jobs: method and env required, seeds default to the sweep's
//! [[exclude]]                 # drop jobs matching every key given (a list matches any of it)
//! ```
//!
//! Keys whose value is itself a list (`actor_hidden = [64, 64]`) form an axis from a list of
//! lists. Every error names the file, line, column and key.

use crate::catalog::Catalog;
use crate::config::{Schema, same_value};
use crate::train::{JobSpec, ResolveError};
use serde::Deserialize;
use serde_json::{Map, Value};
use std::collections::{BTreeMap, HashSet};
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use toml::Spanned;

/// An error in a sweep file, located where it is known.
#[derive(Debug, Clone, PartialEq)]
pub struct SpecError {
    pub file: PathBuf,
    /// 1-based line and column.
    pub location: Option<(usize, usize)>,
    pub message: String,
}

impl fmt::Display for SpecError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.location {
            Some((line, col)) => {
                write!(f, "{}:{line}:{col}: {}", self.file.display(), self.message)
            }
            None => write!(f, "{}: {}", self.file.display(), self.message),
        }
    }
}

impl std::error::Error for SpecError {}

/// A parsed and expanded sweep.
#[derive(Debug, Clone)]
pub struct Sweep {
    pub name: String,
    pub description: Option<String>,
    pub file: PathBuf,
    /// The file's text, as stored in the database's `sweeps` table.
    pub text: String,
    pub jobs: Vec<JobSpec>,
    /// Things that are allowed but probably unintended (an exclude rule that matches nothing).
    pub warnings: Vec<String>,
    /// The catalog the file was read against, which every job carries too.
    pub catalog: Arc<Catalog>,
}

type Params = BTreeMap<Spanned<String>, Spanned<toml::Value>>;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    sweep: RawHeader,
    #[serde(default)]
    defaults: Params,
    #[serde(default)]
    method: BTreeMap<Spanned<String>, Params>,
    #[serde(default)]
    env: BTreeMap<Spanned<String>, Params>,
    #[serde(default)]
    include: Vec<Params>,
    #[serde(default)]
    exclude: Vec<Params>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHeader {
    name: Spanned<String>,
    #[serde(default)]
    description: Option<String>,
    methods: Spanned<Vec<Spanned<String>>>,
    envs: Spanned<Vec<Spanned<String>>>,
    seeds: Spanned<toml::Value>,
}

/// One grid axis: the candidate values of a key and where they were written.
#[derive(Debug, Clone)]
struct Axis {
    values: Vec<Value>,
    span: Range<usize>,
}

type Axes = BTreeMap<String, Axis>;

/// Jobs to expand: a method on an env, its seeds and axes, and where the file asked for them.
struct Block {
    method: String,
    env: String,
    seeds: Vec<u64>,
    axes: Axes,
    span: Range<usize>,
}

const JOB_FIELDS: [&str; 3] = ["method", "env", "seed"];

struct Parser<'a> {
    catalog: &'a Arc<Catalog>,
    file: &'a Path,
    text: &'a str,
}

impl Parser<'_> {
    fn error(&self, span: Option<Range<usize>>, message: impl Into<String>) -> SpecError {
        SpecError {
            file: self.file.to_path_buf(),
            location: span.map(|s| line_col(self.text, s.start)),
            message: message.into(),
        }
    }

    /// A layer of hyperparameters (defaults, env.X, method.X, include) as axes.
    fn axes(
        &self,
        params: &Params,
        table: &str,
        allow_job_fields: bool,
    ) -> Result<Axes, SpecError> {
        let mut axes = Axes::new();
        for (key, value) in params {
            let name = key.get_ref().as_str();
            if JOB_FIELDS.contains(&name) {
                if allow_job_fields {
                    continue;
                }
                return Err(self.error(
                    Some(key.span()),
                    format!("`{name}` cannot be set in [{table}]; use [sweep] or [[include]]"),
                ));
            }
            let list_valued = self
                .catalog
                .schema()
                .list_valued(name)
                .map_err(|e| self.error(Some(key.span()), format!("in [{table}]: {e}")))?;
            axes.insert(
                name.to_string(),
                self.axis(name, value, list_valued, table)?,
            );
        }
        Ok(axes)
    }

    fn axis(
        &self,
        key: &str,
        value: &Spanned<toml::Value>,
        list_valued: bool,
        table: &str,
    ) -> Result<Axis, SpecError> {
        let json = self.json(value)?;
        let values = match json {
            Value::Array(items)
                if !list_valued || items.iter().all(Value::is_array) && !items.is_empty() =>
            {
                items
            }
            other => vec![other],
        };
        if values.is_empty() {
            return Err(self.error(
                Some(value.span()),
                format!(
                    "`{key}` in [{table}] is an empty list: a grid axis needs at least one value"
                ),
            ));
        }
        for v in &values {
            self.catalog
                .schema()
                .check_value(key, v)
                .map_err(|e| self.error(Some(value.span()), format!("in [{table}]: {e}")))?;
        }
        Ok(Axis {
            values,
            span: value.span(),
        })
    }

    fn json(&self, value: &Spanned<toml::Value>) -> Result<Value, SpecError> {
        if contains_datetime(value.get_ref()) {
            return Err(self.error(Some(value.span()), "dates are not hyperparameter values"));
        }
        serde_json::to_value(value.get_ref())
            .map_err(|e| self.error(Some(value.span()), e.to_string()))
    }

    fn names(
        &self,
        list: &Spanned<Vec<Spanned<String>>>,
        key: &str,
        known: &[&str],
    ) -> Result<Vec<Spanned<String>>, SpecError> {
        if list.get_ref().is_empty() {
            return Err(self.error(
                Some(list.span()),
                format!("[sweep] {key} is empty: nothing to run"),
            ));
        }
        let mut seen = HashSet::new();
        for name in list.get_ref() {
            if !known.contains(&name.get_ref().as_str()) {
                return Err(self.error(
                    Some(name.span()),
                    format!(
                        "[sweep] {key}: unknown name `{}`{}; allowed: {}",
                        name.get_ref(),
                        crate::suggest::hint(name.get_ref(), known.iter().copied()),
                        known.join(", ")
                    ),
                ));
            }
            if !seen.insert(name.get_ref().clone()) {
                return Err(self.error(
                    Some(name.span()),
                    format!("[sweep] {key}: `{}` listed twice", name.get_ref()),
                ));
            }
        }
        Ok(list.get_ref().clone())
    }

    fn seeds(&self, value: &Spanned<toml::Value>, key: &str) -> Result<Vec<u64>, SpecError> {
        let bad = || {
            self.error(
                Some(value.span()),
                format!("`{key}` must be a count (seeds = 5 means 0..5) or a list of distinct non-negative integers"),
            )
        };
        let seeds: Vec<u64> = match value.get_ref() {
            toml::Value::Integer(n) if *n > 0 => (0..*n as u64).collect(),
            toml::Value::Integer(_) => {
                return Err(self.error(
                    Some(value.span()),
                    format!("`{key}` is {}: no seeds, nothing to run", value.get_ref()),
                ));
            }
            toml::Value::Array(items) => items
                .iter()
                .map(|v| {
                    v.as_integer()
                        .and_then(|i| u64::try_from(i).ok())
                        .ok_or_else(bad)
                })
                .collect::<Result<_, _>>()?,
            _ => return Err(bad()),
        };
        if seeds.is_empty() {
            return Err(self.error(
                Some(value.span()),
                format!("`{key}` is empty: no seeds, nothing to run"),
            ));
        }
        if seeds.iter().collect::<HashSet<_>>().len() != seeds.len() {
            return Err(bad());
        }
        Ok(seeds)
    }

    /// Strings given for `method` or `env` in an include or exclude entry.
    fn strings(
        &self,
        value: &Spanned<toml::Value>,
        key: &str,
        known: &[&str],
    ) -> Result<Vec<String>, SpecError> {
        let items: Vec<&toml::Value> = match value.get_ref() {
            toml::Value::Array(items) => items.iter().collect(),
            v => vec![v],
        };
        items
            .into_iter()
            .map(|v| match v.as_str() {
                Some(s) if known.contains(&s) => Ok(s.to_string()),
                other => Err(self.error(
                    Some(value.span()),
                    format!(
                        "`{key}`{} must be one of (or a list of): {}",
                        other
                            .map(|s| format!(
                                ": unknown name `{s}`{}",
                                crate::suggest::hint(s, known.iter().copied())
                            ))
                            .unwrap_or_default(),
                        known.join(", ")
                    ),
                )),
            })
            .collect()
    }
}

/// Reads and expands the sweep file at `path`.
impl Sweep {
    /// The same sweep with `set` over every job (`run --set key=value`); the jobs it changes
    /// get new keys, as any other setting would give them.
    pub fn with_overrides(mut self, set: &Map<String, Value>) -> anyhow::Result<Self> {
        if set.is_empty() {
            return Ok(self);
        }
        for job in &mut self.jobs {
            let mut overrides = job.config.to_map();
            overrides.extend(set.clone());
            *job = JobSpec::resolve(&self.catalog, &job.method, &job.env, job.seed, &overrides)
                .map_err(|e| anyhow::anyhow!("--set: {e}"))?;
        }
        Ok(self)
    }

    /// Only the jobs matching every `key=value` of `filter`: `method`, `env`, `seed` or any
    /// hyperparameter (`run --filter method=savo,env=mine`).
    pub fn filtered(mut self, filter: &[(String, Value)]) -> anyhow::Result<Self> {
        for (key, _) in filter {
            if !JOB_FIELDS.contains(&key.as_str()) {
                self.catalog
                    .schema()
                    .list_valued(key)
                    .map_err(|e| anyhow::anyhow!("--filter: {e}"))?;
            }
        }
        self.jobs.retain(|job| {
            let config = job.config.to_map();
            filter.iter().all(|(key, want)| match key.as_str() {
                "method" => want.as_str() == Some(job.method.as_str()),
                "env" => want.as_str() == Some(job.env.as_str()),
                "seed" => want.as_u64() == Some(job.seed),
                _ => config.get(key).is_some_and(|v| same_value(v, want)),
            })
        });
        Ok(self)
    }
}

/// One of `count` disjoint parts of a sweep's jobs (`--shard index/count`), as a Slurm array
/// task runs it: every `count`-th job from the `index`-th, in the file's order, so that each
/// shard gets a like mix of methods and tasks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        let bad = || format!("`{text}`: expected INDEX/COUNT with 0 <= INDEX < COUNT, e.g. 0/4");
        let (index, count) = text.split_once('/').ok_or_else(bad)?;
        let index: usize = index.trim().parse().map_err(|_| bad())?;
        let count: usize = count.trim().parse().map_err(|_| bad())?;
        if index >= count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }
}

impl Sweep {
    /// Only `shard`'s jobs.
    pub fn sharded(mut self, shard: Shard) -> Self {
        self.jobs = std::mem::take(&mut self.jobs)
            .into_iter()
            .skip(shard.index)
            .step_by(shard.count)
            .collect();
        self
    }
}

pub fn load(catalog: &Arc<Catalog>, path: &Path) -> Result<Sweep, SpecError> {
    let text = std::fs::read_to_string(path).map_err(|e| SpecError {
        file: path.to_path_buf(),
        location: None,
        message: format!("cannot read sweep file: {e}"),
    })?;
    parse(catalog, &text, path)
}

/// Parses and expands sweep `text` against `catalog`'s methods, tasks and keys; `file` names it
/// in errors.
///
/// ```
/// let text = r#"
/// [sweep]
/// name = "demo"
/// methods = ["td3"]
/// envs = ["pendulum"]
/// seeds = 2
/// [defaults]
/// gamma = [0.9, 0.99]
/// "#;
/// let catalog = savo::catalog::Catalog::builtin();
/// let sweep = savo::sweep::parse(&catalog, text, "demo.toml".as_ref()).unwrap();
/// assert_eq!(sweep.jobs.len(), 4);
/// let typo = text.replace("gamma", "gama");
/// let err = savo::sweep::parse(&catalog, &typo, "demo.toml".as_ref()).unwrap_err();
/// assert!(err.to_string().starts_with("demo.toml:8:1: in [defaults]: unknown hyperparameter `gama`"));
/// ```
pub fn parse(catalog: &Arc<Catalog>, text: &str, file: &Path) -> Result<Sweep, SpecError> {
    let p = Parser {
        catalog,
        file,
        text,
    };
    let raw: RawFile =
        toml::from_str(text).map_err(|e| p.error(e.span(), e.message().trim().to_string()))?;
    let header = &raw.sweep;
    let name = header.name.get_ref().trim().to_string();
    if name.is_empty() {
        return Err(p.error(Some(header.name.span()), "[sweep] name is empty"));
    }
    let blocks = p.blocks(&raw)?;
    let rules = raw
        .exclude
        .iter()
        .map(|entry| exclude_rule(&p, entry))
        .collect::<Result<Vec<_>, _>>()?;
    let expanded = p.expand(blocks, &rules)?;
    if expanded.jobs.is_empty() {
        return Err(p.error(None, "the grid is empty: every job is excluded"));
    }
    let warnings = p.warnings(&rules, &expanded);
    Ok(Sweep {
        name,
        description: header.description.clone(),
        file: file.to_path_buf(),
        text: text.to_string(),
        jobs: expanded.jobs,
        warnings,
        catalog: catalog.clone(),
    })
}

/// The jobs of a file's grid and includes, and what its exclude rules did to them.
struct Expanded {
    jobs: Vec<JobSpec>,
    /// How many jobs each exclude rule dropped.
    rule_hits: Vec<usize>,
    /// Methods whose list length (K, or the candidate count) the file leaves at its default 1.
    list_len_unset: Vec<String>,
}

impl Parser<'_> {
    /// The grid's blocks (every method with every env) and then the includes', each with its
    /// axes: `[defaults]`, then `[env.X]`, then `[method.X]`, then the include's own keys.
    fn blocks(&self, raw: &RawFile) -> Result<Vec<Block>, SpecError> {
        let header = &raw.sweep;
        let methods = self.names(&header.methods, "methods", &self.catalog.methods().names())?;
        let envs = self.names(&header.envs, "envs", &self.catalog.tasks().names())?;
        let seeds = self.seeds(&header.seeds, "seeds")?;
        let defaults = self.axes(&raw.defaults, "defaults", false)?;
        // [method.X] and [env.X] tables apply wherever X runs: the grid's lists and the includes.
        let mut method_names: Vec<String> = methods.iter().map(|m| m.get_ref().clone()).collect();
        let mut env_names: Vec<String> = envs.iter().map(|e| e.get_ref().clone()).collect();
        for entry in &raw.include {
            for (key, value) in entry {
                match key.get_ref().as_str() {
                    "method" => method_names.extend(self.strings(
                        value,
                        "method",
                        &self.catalog.methods().names(),
                    )?),
                    "env" => env_names.extend(self.strings(
                        value,
                        "env",
                        &self.catalog.tasks().names(),
                    )?),
                    _ => {}
                }
            }
        }
        let method_axes = overrides(self, &raw.method, "method", &method_names)?;
        let env_axes = overrides(self, &raw.env, "env", &env_names)?;
        let axes_of = |method: &str, env: &str| {
            let mut axes = defaults.clone();
            axes.extend(env_axes.get(env).cloned().unwrap_or_default());
            axes.extend(method_axes.get(method).cloned().unwrap_or_default());
            axes
        };

        let mut blocks = Vec::new();
        for m in &methods {
            for e in &envs {
                blocks.push(Block {
                    method: m.get_ref().clone(),
                    env: e.get_ref().clone(),
                    seeds: seeds.clone(),
                    axes: axes_of(m.get_ref(), e.get_ref()),
                    span: m.span(),
                });
            }
        }
        for entry in &raw.include {
            let field = |k: &str| {
                entry
                    .iter()
                    .find(|(key, _)| key.get_ref() == k)
                    .map(|(_, v)| v)
            };
            let entry_span = entry.values().next().map(|v| v.span());
            let (Some(m), Some(e)) = (field("method"), field("env")) else {
                return Err(self.error(entry_span, "[[include]] needs both `method` and `env`"));
            };
            let include_axes = self.axes(entry, "include", true)?;
            let include_seeds = match field("seed") {
                Some(s) => self.seeds(s, "seed")?,
                None => seeds.clone(),
            };
            for method in self.strings(m, "method", &self.catalog.methods().names())? {
                for env in self.strings(e, "env", &self.catalog.tasks().names())? {
                    let mut axes = axes_of(&method, &env);
                    axes.extend(include_axes.clone());
                    blocks.push(Block {
                        method: method.clone(),
                        env,
                        seeds: include_seeds.clone(),
                        axes,
                        span: entry_span.clone().unwrap_or(0..0),
                    });
                }
            }
        }
        Ok(blocks)
    }

    /// Every block's jobs, one per combination of its axes and seed, that no rule drops; a
    /// job that two blocks both ask for runs once.
    fn expand(&self, blocks: Vec<Block>, rules: &[ExcludeRule]) -> Result<Expanded, SpecError> {
        let mut out = Expanded {
            jobs: Vec::new(),
            rule_hits: vec![0; rules.len()],
            list_len_unset: Vec::new(),
        };
        let mut keys = HashSet::new();
        for block in blocks {
            for combo in cartesian(&block.axes) {
                for &seed in &block.seeds {
                    let dropped: Vec<usize> = (0..rules.len())
                        .filter(|i| rules[*i].drops_unresolved(&block.method, &block.env, seed))
                        .collect();
                    if !dropped.is_empty() {
                        for i in dropped {
                            out.rule_hits[i] += 1;
                        }
                        continue;
                    }
                    let overrides: Map<String, Value> =
                        combo.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
                    let job =
                        JobSpec::resolve(self.catalog, &block.method, &block.env, seed, &overrides)
                            .map_err(|err| self.job_error(&err, &block, &combo, seed))?;
                    let matched: Vec<usize> = (0..rules.len())
                        .filter(|i| rules[*i].matches(&job))
                        .collect();
                    for i in &matched {
                        out.rule_hits[*i] += 1;
                    }
                    if matched.is_empty() && keys.insert(job.key()) {
                        let unset = job.config.list_len == 1
                            && !overrides.contains_key("list_len")
                            && self.catalog.reads_key(&job.method, &job.env, "list_len");
                        if unset && !out.list_len_unset.contains(&job.method) {
                            out.list_len_unset.push(job.method.clone());
                        }
                        out.jobs.push(job);
                    }
                }
            }
        }
        Ok(out)
    }

    /// A job that does not resolve, at the line of the key at fault where the error names one
    /// (else at what asked for the block), with the job's setting.
    fn job_error(
        &self,
        err: &ResolveError,
        block: &Block,
        combo: &[(String, Value)],
        seed: u64,
    ) -> SpecError {
        let key = err.key();
        let at = block
            .axes
            .iter()
            .find(|(k, _)| Some(k.as_str()) == key)
            .map_or(block.span.clone(), |(_, a)| a.span.clone());
        let setting: Vec<String> = combo.iter().map(|(k, v)| format!("{k}={v}")).collect();
        self.error(
            Some(at),
            format!(
                "{err} (job: method={} env={} seed={seed} {})",
                block.method,
                block.env,
                setting.join(" ")
            ),
        )
    }

    /// What is allowed but probably unintended: a rule that drops nothing, a list method left
    /// at a list of one.
    fn warnings(&self, rules: &[ExcludeRule], expanded: &Expanded) -> Vec<String> {
        let file = self.file.display();
        let mut warnings: Vec<String> = rules
            .iter()
            .zip(&expanded.rule_hits)
            .filter(|(_, hits)| **hits == 0)
            .map(|(rule, _)| {
                let (line, col) = line_col(self.text, rule.span.start);
                format!("{file}:{line}:{col}: this [[exclude]] rule matches no job")
            })
            .collect();
        for method in &expanded.list_len_unset {
            warnings.push(format!(
                "{file}: {method} runs with list_len = 1, the default, which for it is a list of \
                 one (TD3's action alone): set list_len in [defaults] or [method.{method}]"
            ));
        }
        warnings
    }
}

/// `[method.X]` or `[env.X]` tables, each X checked against the sweep's own list.
fn overrides(
    p: &Parser,
    tables: &BTreeMap<Spanned<String>, Params>,
    kind: &str,
    listed: &[String],
) -> Result<BTreeMap<String, Axes>, SpecError> {
    let mut out = BTreeMap::new();
    for (name, params) in tables {
        if !listed.contains(name.get_ref()) {
            let mut names: Vec<&str> = listed.iter().map(String::as_str).collect();
            names.sort_unstable();
            names.dedup();
            return Err(p.error(
                Some(name.span()),
                format!(
                    "[{kind}.{}] is not in [sweep] {kind}s nor in an [[include]] ({})",
                    name.get_ref(),
                    names.join(", ")
                ),
            ));
        }
        let table = format!("{kind}.{}", name.get_ref());
        out.insert(name.get_ref().clone(), p.axes(params, &table, false)?);
    }
    Ok(out)
}

struct ExcludeRule {
    methods: Option<Vec<String>>,
    envs: Option<Vec<String>>,
    seeds: Option<Vec<u64>>,
    /// Canonical values: what the resolved config holds for these keys.
    params: Vec<(String, Vec<Value>)>,
    span: Range<usize>,
}

impl ExcludeRule {
    fn matches(&self, job: &JobSpec) -> bool {
        let config = job.config.to_map();
        self.matches_names(&job.method, &job.env, job.seed)
            && self.params.iter().all(|(k, vs)| vs.contains(&config[k]))
    }

    fn matches_names(&self, method: &str, env: &str, seed: u64) -> bool {
        self.methods
            .as_ref()
            .is_none_or(|m| m.iter().any(|x| x == method))
            && self
                .envs
                .as_ref()
                .is_none_or(|e| e.iter().any(|x| x == env))
            && self.seeds.as_ref().is_none_or(|s| s.contains(&seed))
    }

    /// A rule of names and seeds only drops a job before it is resolved, so that it can drop
    /// pairs that would not resolve (a continuous-only method on a discrete task).
    fn drops_unresolved(&self, method: &str, env: &str, seed: u64) -> bool {
        self.params.is_empty() && self.matches_names(method, env, seed)
    }
}

fn exclude_rule(p: &Parser, entry: &Params) -> Result<ExcludeRule, SpecError> {
    let span = entry.values().next().map(|v| v.span());
    let Some(span) = span else {
        return Err(p.error(
            None,
            "an [[exclude]] rule is empty: it would drop every job",
        ));
    };
    let mut rule = ExcludeRule {
        methods: None,
        envs: None,
        seeds: None,
        params: Vec::new(),
        span,
    };
    for (key, value) in entry {
        match key.get_ref().as_str() {
            "method" => {
                rule.methods = Some(p.strings(value, "method", &p.catalog.methods().names())?)
            }
            "env" => rule.envs = Some(p.strings(value, "env", &p.catalog.tasks().names())?),
            "seed" => {
                rule.seeds = Some(match value.get_ref() {
                    toml::Value::Integer(i) if *i >= 0 => vec![*i as u64],
                    _ => p.seeds(value, "seed")?,
                })
            }
            name => {
                let schema = p.catalog.schema();
                let list_valued = schema
                    .list_valued(name)
                    .map_err(|e| p.error(Some(key.span()), format!("in [[exclude]]: {e}")))?;
                let axis = p.axis(name, value, list_valued, "exclude")?;
                let canonical = axis
                    .values
                    .iter()
                    .map(|v| canonical(schema, name, v))
                    .collect();
                rule.params.push((name.to_string(), canonical));
            }
        }
    }
    Ok(rule)
}

/// The value a resolved config stores for `key` = `value` (e.g. 3 becomes 3.0 for a float key).
fn canonical(schema: &Schema, key: &str, value: &Value) -> Value {
    let mut map = Map::new();
    map.insert(key.to_string(), value.clone());
    schema
        .resolve(&map)
        .map(|c| c.to_map()[key].clone())
        .unwrap_or_else(|_| value.clone())
}

/// Every combination of one value per axis, in key order.
fn cartesian(axes: &Axes) -> Vec<Vec<(String, Value)>> {
    axes.iter().fold(vec![Vec::new()], |combos, (key, axis)| {
        combos
            .into_iter()
            .flat_map(|combo| {
                axis.values.iter().map(move |v| {
                    let mut next = combo.clone();
                    next.push((key.clone(), v.clone()));
                    next
                })
            })
            .collect()
    })
}

fn contains_datetime(value: &toml::Value) -> bool {
    match value {
        toml::Value::Datetime(_) => true,
        toml::Value::Array(items) => items.iter().any(contains_datetime),
        toml::Value::Table(t) => t.values().any(contains_datetime),
        _ => false,
    }
}

/// 1-based line and column of byte `offset` in `text`.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

//! Slurm job arrays: each array task runs one shard of a sweep into its own SQLite file
//! (SQLite on a network file system is not safe to share), and a job that depends on the
//! array merges the shards and renders the figures.
//!
//! Slurm sends SIGTERM before a task's time limit (`--signal`); `run` then stops its jobs
//! cleanly, so a resubmitted array picks them up where the shard's database says.

use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};
use std::process::Command;

/// What `savo-sweep slurm` writes into the batch scripts.
#[derive(Debug, Clone, PartialEq)]
pub struct SlurmOptions {
    /// Array tasks (shards).
    pub array: usize,
    pub partition: Option<String>,
    /// Slurm's time limit per task, e.g. `12:00:00`.
    pub time: Option<String>,
    /// Cores per task; each runs this many jobs at once.
    pub cpus_per_task: usize,
    /// Memory per task, e.g. `8G`.
    pub mem: Option<String>,
    /// Where the shards' databases go, one `I.sqlite` per task.
    pub shards: PathBuf,
    /// The database the merge job writes into.
    pub into: PathBuf,
    /// Where the merge job renders the figures, if anywhere.
    pub report: Option<PathBuf>,
    /// Arguments every task's `run` gets beside the shard (`--filter`, `--set`).
    pub run_args: Vec<String>,
}

/// The two batch scripts of a sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct Scripts {
    pub array: String,
    pub merge: String,
}

/// Seconds of warning Slurm gives before the time limit (SIGTERM), for jobs to stop cleanly.
const STOP_WARNING_SECONDS: u32 = 120;

/// The instruction-set extensions beyond x86-64's baseline that this binary was compiled to
/// assume (`cargo build-native`, `-C target-cpu=native`): a node without one of them stops
/// the program with SIGILL. Empty for the default, portable build.
pub fn cpu_specific_features() -> Vec<&'static str> {
    [
        ("sse4.2", cfg!(target_feature = "sse4.2")),
        ("avx", cfg!(target_feature = "avx")),
        ("avx2", cfg!(target_feature = "avx2")),
        ("fma", cfg!(target_feature = "fma")),
        ("bmi2", cfg!(target_feature = "bmi2")),
        ("avx512f", cfg!(target_feature = "avx512f")),
    ]
    .into_iter()
    .filter_map(|(name, on)| on.then_some(name))
    .collect()
}

/// What `slurm` says when the binary the scripts run was built for one CPU.
pub fn portability_warning(features: &[&str]) -> Option<String> {
    (!features.is_empty()).then(|| {
        format!(
            "warning: this savo-sweep was built for one CPU (it assumes {}: `cargo \
             build-native`, `-C target-cpu=native`), and every array task runs it; a compute \
             node without them stops with SIGILL. For a mixed cluster, run the default build, \
             which assumes only x86-64's baseline: cargo build --release (then \
             target/release/savo-sweep slurm ...)",
            features.join(", ")
        )
    })
}

/// The array script and the merge script for `spec`, run by the `savo-sweep` at `exe` from
/// folder `workdir` (the folder `sbatch` runs in).
pub fn scripts(
    spec: &Path,
    name: &str,
    options: &SlurmOptions,
    exe: &Path,
    workdir: &Path,
) -> Scripts {
    let quoted = |p: &Path| shell_quote(&p.display().to_string());
    let logs = options.shards.join("logs");
    let mut header = vec![
        "#!/bin/bash".to_string(),
        format!("#SBATCH --job-name=savo-{name}"),
        format!("#SBATCH --chdir={}", workdir.display()),
    ];
    if let Some(p) = &options.partition {
        header.push(format!("#SBATCH --partition={p}"));
    }
    let mut array = header.clone();
    array.push(format!("#SBATCH --array=0-{}", options.array - 1));
    array.push(format!("#SBATCH --cpus-per-task={}", options.cpus_per_task));
    if let Some(t) = &options.time {
        array.push(format!("#SBATCH --time={t}"));
    }
    if let Some(m) = &options.mem {
        array.push(format!("#SBATCH --mem={m}"));
    }
    array.push(format!("#SBATCH --output={}/%A_%a.out", logs.display()));
    // To the batch shell, which `exec` makes savo-sweep itself.
    array.push(format!("#SBATCH --signal=B:TERM@{STOP_WARNING_SECONDS}"));
    let run_args: String = options
        .run_args
        .iter()
        .map(|a| format!(" {}", shell_quote(a)))
        .collect();
    array.extend([
        "set -euo pipefail".to_string(),
        format!(
            "# Shard I of {n} runs every {n}-th job from the I-th into its own database.",
            n = options.array
        ),
        format!(
            "exec {exe} --db {shards}/${{SLURM_ARRAY_TASK_ID}}.sqlite run {spec} \
             --shard ${{SLURM_ARRAY_TASK_ID}}/{n} --jobs ${{SLURM_CPUS_PER_TASK:-{c}}} --quiet{run_args}",
            exe = quoted(exe),
            shards = quoted(&options.shards),
            spec = quoted(spec),
            n = options.array,
            c = options.cpus_per_task,
        ),
    ]);
    let mut merge = header;
    merge.push("#SBATCH --cpus-per-task=1".into());
    merge.push(format!("#SBATCH --output={}/merge_%j.out", logs.display()));
    merge.push("set -euo pipefail".into());
    let shard_files: String = (0..options.array)
        .map(|i| format!(" {}", quoted(&options.shards.join(format!("{i}.sqlite")))))
        .collect();
    // A missing shard fails the job, after the others are merged and the figures drawn.
    merge.push(format!(
        "{exe} merge{shard_files} --into {into} || status=$?",
        exe = quoted(exe),
        into = quoted(&options.into),
    ));
    if let Some(out) = &options.report {
        merge.push(format!(
            "{exe} --db {into} report --sweep {name} --out {out}",
            exe = quoted(exe),
            into = quoted(&options.into),
            name = shell_quote(name),
            out = quoted(out),
        ));
    }
    merge.push("exit ${status:-0}".into());
    Scripts {
        array: array.join("\n") + "\n",
        merge: merge.join("\n") + "\n",
    }
}

/// Writes `scripts`' two files into `folder` as `NAME.sbatch` and `NAME-merge.sbatch`, and
/// makes the tasks' log folder: the two paths.
pub fn write(
    scripts: &Scripts,
    name: &str,
    options: &SlurmOptions,
    folder: &Path,
) -> Result<(PathBuf, PathBuf)> {
    std::fs::create_dir_all(options.shards.join("logs"))?;
    std::fs::create_dir_all(folder)?;
    let array = folder.join(format!("{name}.sbatch"));
    let merge = folder.join(format!("{name}-merge.sbatch"));
    std::fs::write(&array, &scripts.array)
        .with_context(|| format!("cannot write {}", array.display()))?;
    std::fs::write(&merge, &scripts.merge)
        .with_context(|| format!("cannot write {}", merge.display()))?;
    Ok((array, merge))
}

/// Submits the array script, then the merge script to start once every task has ended
/// (`afterany`: a failed task's jobs are in its shard, as failed). `wait` blocks until the
/// merge has run. Returns the two Slurm job ids.
pub fn submit(array: &Path, merge: &Path, wait: bool) -> Result<(String, String)> {
    let array_id = sbatch(&[array.as_os_str()])?;
    let dependency = format!("--dependency=afterany:{array_id}");
    let mut args = vec![std::ffi::OsStr::new(&dependency)];
    if wait {
        args.push("--wait".as_ref());
    }
    args.push(merge.as_os_str());
    let merge_id = sbatch(&args)?;
    Ok((array_id, merge_id))
}

fn sbatch(args: &[&std::ffi::OsStr]) -> Result<String> {
    let output = Command::new("sbatch")
        .arg("--parsable")
        .args(args)
        .output()
        .context("cannot run sbatch: is Slurm installed here? (scripts/slurm-local.sh starts a one-node cluster)")?;
    if !output.status.success() {
        bail!(
            "sbatch {:?} failed: {}",
            args,
            String::from_utf8_lossy(&output.stderr).trim()
        );
    }
    // `--parsable` prints "id" or "id;cluster"; `--wait` may add lines after it.
    let text = String::from_utf8_lossy(&output.stdout);
    let id = text
        .lines()
        .next()
        .and_then(|l| l.split(';').next())
        .map(str::trim)
        .filter(|id| !id.is_empty())
        .with_context(|| format!("sbatch printed no job id: {text:?}"))?;
    Ok(id.to_string())
}

/// `text` as one shell word.
fn shell_quote(text: &str) -> String {
    let plain = |c: char| c.is_ascii_alphanumeric() || "/._-+=:,@%".contains(c);
    if !text.is_empty() && text.chars().all(plain) {
        text.to_string()
    } else {
        format!("'{}'", text.replace('\'', r"'\''"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn options() -> SlurmOptions {
        SlurmOptions {
            array: 4,
            partition: Some("cpu".into()),
            time: Some("02:00:00".into()),
            cpus_per_task: 2,
            mem: None,
            shards: "results/shards".into(),
            into: "results/results.sqlite".into(),
            report: Some("figures".into()),
            run_args: vec!["--set".into(), "actor_hidden=[64, 64]".into()],
        }
    }

    #[test]
    fn a_binary_built_for_one_cpu_is_named_with_its_fix() {
        assert_eq!(portability_warning(&[]), None);
        let text = portability_warning(&["avx2", "avx512f"]).unwrap();
        assert!(
            text.contains("avx2, avx512f") && text.contains("SIGILL"),
            "{text}"
        );
        assert!(text.contains("cargo build --release"), "{text}");
        // The default build, which the tests run on (CI's included), assumes none of them:
        // its binary runs on every x86-64 (`cargo build-native` is the opt-in).
        assert_eq!(
            cpu_specific_features(),
            Vec::<&str>::new(),
            "the default build must assume only x86-64's baseline (.cargo/config.toml)"
        );
    }

    #[test]
    fn the_array_runs_one_shard_per_task_and_the_merge_reads_them_all() {
        let s = scripts(
            Path::new("sweeps/paper.toml"),
            "paper",
            &options(),
            Path::new("/opt/savo sweep/savo-sweep"),
            Path::new("/home/me/savo"),
        );
        for line in [
            "#SBATCH --array=0-3",
            "#SBATCH --partition=cpu",
            "#SBATCH --time=02:00:00",
            "#SBATCH --cpus-per-task=2",
            "#SBATCH --chdir=/home/me/savo",
            "#SBATCH --signal=B:TERM@120",
            "exec '/opt/savo sweep/savo-sweep' --db results/shards/${SLURM_ARRAY_TASK_ID}.sqlite \
             run sweeps/paper.toml --shard ${SLURM_ARRAY_TASK_ID}/4 --jobs ${SLURM_CPUS_PER_TASK:-2} \
             --quiet --set 'actor_hidden=[64, 64]'",
        ] {
            assert!(s.array.lines().any(|l| l == line), "{line}\n{}", s.array);
        }
        assert!(s.merge.contains(
            "merge results/shards/0.sqlite results/shards/1.sqlite results/shards/2.sqlite \
             results/shards/3.sqlite --into results/results.sqlite || status=$?"
        ));
        assert!(s.merge.ends_with("exit ${status:-0}\n"));
        assert!(s.merge.contains("report --sweep paper --out figures"));
        assert!(!s.merge.contains("--array"));
    }

    #[test]
    fn quoting_keeps_words_whole() {
        assert_eq!(shell_quote("a/b.toml"), "a/b.toml");
        assert_eq!(shell_quote("it's"), r"'it'\''s'");
        assert_eq!(shell_quote(""), "''");
    }
}

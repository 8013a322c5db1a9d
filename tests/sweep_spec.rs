//! Sweep files: expansion and every error case, each naming file, line and key.

use savo::catalog::Catalog;
use savo::sweep::{SpecError, Sweep, parse};
use std::path::Path;

fn ok(text: &str) -> Sweep {
    parse(&Catalog::builtin(), text, Path::new("t.toml")).unwrap_or_else(|e| panic!("{e}"))
}

fn err(text: &str) -> SpecError {
    parse(&Catalog::builtin(), text, Path::new("t.toml")).expect_err("should not parse")
}

/// Asserts that the error is located at `line` and its message contains every fragment.
fn assert_err(text: &str, line: Option<usize>, fragments: &[&str]) {
    let e = err(text);
    let shown = e.to_string();
    assert!(shown.starts_with("t.toml:"), "{shown}");
    assert_eq!(e.location.map(|l| l.0), line, "{shown}");
    for f in fragments {
        assert!(shown.contains(f), "`{f}` not in: {shown}");
    }
}

const HEADER: &str =
    "[sweep]\nname = \"t\"\nmethods = [\"td3\"]\nenvs = [\"pendulum\", \"landscape\"]\nseeds = 2\n";

#[test]
fn expands_methods_envs_seeds_and_axes() {
    let sweep = ok(&format!(
        "{HEADER}[defaults]\ncritic_lr = [1e-3, 3e-4]\ntotal_steps = 500\nactor_hidden = [[64, 64], [32]]\n"
    ));
    assert_eq!(sweep.name, "t");
    assert_eq!(sweep.jobs.len(), 2 * 2 * 2 * 2);
    let keys: std::collections::HashSet<String> = sweep.jobs.iter().map(|j| j.key()).collect();
    assert_eq!(keys.len(), sweep.jobs.len(), "keys are distinct");
    assert!(sweep.jobs.iter().all(|j| j.config.total_steps == 500));
    assert!(sweep.jobs.iter().any(|j| j.config.actor_hidden == vec![32]));
    // Same file, same keys.
    let again = ok(&format!(
        "{HEADER}[defaults]\ncritic_lr = [1e-3, 3e-4]\ntotal_steps = 500\nactor_hidden = [[64, 64], [32]]\n"
    ));
    assert_eq!(
        sweep.jobs.iter().map(|j| j.key()).collect::<Vec<_>>(),
        again.jobs.iter().map(|j| j.key()).collect::<Vec<_>>()
    );
}

#[test]
fn a_list_valued_key_with_a_flat_list_is_one_value() {
    let sweep = ok(&format!("{HEADER}[defaults]\nactor_hidden = [64, 32]\n"));
    assert_eq!(sweep.jobs.len(), 4);
    assert!(
        sweep
            .jobs
            .iter()
            .all(|j| j.config.actor_hidden == vec![64, 32])
    );
}

#[test]
fn overrides_layer_defaults_env_method_and_env_code_defaults() {
    let sweep = ok(&format!(
        "{HEADER}[defaults]\nbatch_size = 64\n[env.landscape]\nbatch_size = 32\neval_episodes = 7\n[method.td3]\ngamma = 0.9\n"
    ));
    for job in &sweep.jobs {
        assert_eq!(job.config.gamma, 0.9);
        match job.env.as_str() {
            "landscape" => assert_eq!((job.config.batch_size, job.config.eval_episodes), (32, 7)),
            _ => {
                assert_eq!(job.config.batch_size, 64);
                assert_eq!(job.config.warmup_steps, 1000, "pendulum's own default");
            }
        }
    }
}

#[test]
fn seeds_as_list_include_and_exclude() {
    let sweep = ok(
        "[sweep]\nname = \"t\"\nmethods = [\"td3\"]\nenvs = [\"pendulum\", \"landscape\"]\nseeds = [3, 7]\n\
         [defaults]\nbatch_size = [32, 64]\n\
         [[exclude]]\nenv = \"landscape\"\nbatch_size = 64\n\
         [[exclude]]\nseed = 7\nenv = \"pendulum\"\n\
         [[include]]\nmethod = \"td3\"\nenv = \"landscape\"\nseed = [11]\ngamma = 0.5\n",
    );
    let summary: Vec<(String, u64, usize, f64)> = sweep
        .jobs
        .iter()
        .map(|j| (j.env.clone(), j.seed, j.config.batch_size, j.config.gamma))
        .collect();
    assert_eq!(
        summary,
        vec![
            ("pendulum".into(), 3, 32, 0.99),
            ("pendulum".into(), 3, 64, 0.99),
            ("landscape".into(), 3, 32, 0.99),
            ("landscape".into(), 7, 32, 0.99),
            ("landscape".into(), 11, 32, 0.5),
        ]
    );
    assert!(sweep.warnings.is_empty(), "{:?}", sweep.warnings);
}

#[test]
fn exclude_compares_canonical_values_and_warns_when_unused() {
    // gamma = 1 (an integer) matches the float 1.0 stored in the config.
    let sweep = ok(&format!(
        "{HEADER}[defaults]\ngamma = [1.0, 0.5]\n[[exclude]]\ngamma = 1\n[[exclude]]\ngamma = 0.25\n"
    ));
    assert!(sweep.jobs.iter().all(|j| j.config.gamma == 0.5));
    assert_eq!(sweep.warnings.len(), 1);
    assert!(
        sweep.warnings[0].starts_with("t.toml:11:"),
        "{}",
        sweep.warnings[0]
    );
}

#[test]
fn exclude_drops_pairs_that_would_not_resolve() {
    let text = "[sweep]\nname = \"t\"\nmethods = [\"td3\", \"savo-joint\"]\nenvs = [\"mine\", \"landscape\"]\nseeds = 1\n[defaults]\nlist_len = 1\n";
    assert_err(text, Some(3), &["savo-joint", "continuous tasks only"]);
    let sweep = ok(&format!(
        "{text}[[exclude]]\nmethod = \"savo-joint\"\nenv = \"mine\"\n"
    ));
    let pairs: Vec<(&str, &str)> = sweep
        .jobs
        .iter()
        .map(|j| (j.method.as_str(), j.env.as_str()))
        .collect();
    assert_eq!(
        pairs,
        [
            ("td3", "mine"),
            ("td3", "landscape"),
            ("savo-joint", "landscape")
        ]
    );
    assert!(sweep.warnings.is_empty(), "{:?}", sweep.warnings);
}

#[test]
fn duplicate_jobs_from_include_are_merged() {
    let sweep = ok(&format!(
        "{HEADER}[[include]]\nmethod = \"td3\"\nenv = \"pendulum\"\n"
    ));
    assert_eq!(sweep.jobs.len(), 4);
}

#[test]
fn syntax_errors_are_located() {
    assert_err(
        &format!("{HEADER}[defaults]\ngamma = \n"),
        Some(7),
        &["expected"],
    );
}

#[test]
fn unknown_keys_are_errors_naming_allowed_ones() {
    assert_err(
        &format!("{HEADER}[defaults]\ncritic_lrr = 1e-3\n"),
        Some(7),
        &["critic_lrr", "known:", "critic_lr"],
    );
    assert_err(
        &format!("{HEADER}[method.td3]\nlistlen = 3\n"),
        Some(7),
        &["[method.td3]", "listlen", "list_len"],
    );
    assert_err(
        &format!("{HEADER}[grid]\nx = 1\n"),
        Some(6),
        &["grid", "defaults"],
    );
    assert_err(
        "[sweep]\nname = \"t\"\nmethod = [\"td3\"]\nenvs = [\"pendulum\"]\nseeds = 1\n",
        Some(3),
        &["method", "methods"],
    );
    assert_err(
        &format!("{HEADER}[[exclude]]\nlr = 1\n"),
        Some(7),
        &["lr", "known:"],
    );
    assert_err(
        &format!("{HEADER}[defaults]\nseed = 1\n"),
        Some(7),
        &["seed", "[defaults]"],
    );
}

/// A typo gets the likely name before the full list; a name like no other gets the list alone.
#[test]
fn typos_get_a_did_you_mean() {
    assert_err(
        "[sweep]\nname = \"t\"\nmethods = [\"sav\"]\nenvs = [\"pendulum\"]\nseeds = 1\n",
        Some(3),
        &["unknown name `sav`; did you mean `savo`?; allowed: td3"],
    );
    assert_err(
        "[sweep]\nname = \"t\"\nmethods = [\"td3\"]\nenvs = [\"hoper\"]\nseeds = 1\n",
        Some(4),
        &["did you mean `hopper`?"],
    );
    assert_err(
        &format!("{HEADER}[defaults]\ngama = 0.9\n"),
        Some(7),
        &["unknown hyperparameter `gama`; did you mean `gamma`?; known: total_steps"],
    );
    assert_err(
        &format!("{HEADER}[[include]]\nmethod = \"wolpertinguer\"\nenv = \"pendulum\"\n"),
        Some(7),
        &["unknown name `wolpertinguer`; did you mean `wolpertinger`?"],
    );
    let e =
        err("[sweep]\nname = \"t\"\nmethods = [\"qqqqqq\"]\nenvs = [\"pendulum\"]\nseeds = 1\n");
    assert!(!e.to_string().contains("did you mean"), "{e}");
    let e = Catalog::builtin()
        .task("recsim-50k")
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("did you mean `recsim-500k`?") || e.contains("did you mean `recsim-100k`?"),
        "{e}"
    );
    let e = Catalog::builtin()
        .method("ensembel")
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.starts_with("unknown method `ensembel`; did you mean `ensemble`?; known methods:"),
        "{e}"
    );
}

#[test]
fn unknown_names_are_errors_listing_allowed_ones() {
    assert_err(
        "[sweep]\nname = \"t\"\nmethods = [\"td4\"]\nenvs = [\"pendulum\"]\nseeds = 1\n",
        Some(3),
        &["td4", "allowed: td3"],
    );
    assert_err(
        "[sweep]\nname = \"t\"\nmethods = [\"td3\"]\nenvs = [\"pendulum\", \"cartpole\"]\nseeds = 1\n",
        Some(4),
        &["cartpole", "pendulum", "landscape"],
    );
    assert_err(
        &format!("{HEADER}[env.hopper]\ngamma = 0.9\n"),
        Some(6),
        &["[env.hopper]", "not in [sweep] envs"],
    );
    assert_err(
        &format!("{HEADER}[[include]]\nmethod = \"x\"\nenv = \"pendulum\"\n"),
        Some(7),
        &["method", "td3"],
    );
    assert_err(
        &format!("{HEADER}[[include]]\nenv = \"pendulum\"\n"),
        Some(7),
        &["needs both"],
    );
}

#[test]
fn bad_values_are_errors_naming_the_key() {
    assert_err(
        &format!("{HEADER}[defaults]\ngamma = 1.5\n"),
        Some(7),
        &["gamma", "[0, 1]"],
    );
    assert_err(
        &format!("{HEADER}[defaults]\ngamma = \"high\"\n"),
        Some(7),
        &["gamma", "invalid type"],
    );
    assert_err(
        &format!("{HEADER}[defaults]\nnoise = \"pink\"\n"),
        Some(7),
        &["noise", "gaussian", "ou"],
    );
    assert_err(
        &format!("{HEADER}[defaults]\nbatch_size = [64, -1]\n"),
        Some(7),
        &["batch_size"],
    );
    assert_err(
        &format!("{HEADER}[defaults]\nactor_hidden = []\n"),
        Some(7),
        &["actor_hidden", "non-empty"],
    );
    assert_err(
        &format!("{HEADER}[defaults]\nwhen = 1979-05-27\n"),
        Some(7),
        &["when"],
    );
    // Valid alone, invalid for the method: located at the key that causes it.
    assert_err(
        &format!("{HEADER}[defaults]\nlist_len = [1, 3]\n"),
        Some(7),
        &["list_len must be 1", "[method.savo]"],
    );
    let cem = "[sweep]\nname = \"t\"\nmethods = [\"cem\", \"wolpertinger\"]\nenvs = [\"pendulum\"]\nseeds = 1\n";
    assert_err(
        &format!("{cem}[defaults]\ngamma = 0.9\n[method.cem]\ninit = \"orthogonal\"\n"),
        Some(9),
        &["method `cem`", "implemented for"],
    );
    assert_err(
        &format!("{cem}[defaults]\nk_frac = 0.1\n"),
        Some(7),
        &["method `wolpertinger`", "needs a discrete task"],
    );
    // Invalid together: located at one of the keys.
    assert_err(
        &format!("{HEADER}[defaults]\nbuffer_size = 10\nbatch_size = 64\n"),
        Some(7),
        &["buffer_size"],
    );
}

#[test]
fn empty_grids_are_errors() {
    assert_err(
        &format!("{HEADER}[defaults]\ngamma = []\n"),
        Some(7),
        &["gamma", "empty list"],
    );
    assert_err(
        "[sweep]\nname = \"t\"\nmethods = []\nenvs = [\"pendulum\"]\nseeds = 1\n",
        Some(3),
        &["methods is empty"],
    );
    assert_err(
        "[sweep]\nname = \"t\"\nmethods = [\"td3\"]\nenvs = [\"pendulum\"]\nseeds = 0\n",
        Some(5),
        &["seeds", "nothing to run"],
    );
    assert_err(
        "[sweep]\nname = \"t\"\nmethods = [\"td3\"]\nenvs = [\"pendulum\"]\nseeds = []\n",
        Some(5),
        &["seeds", "empty"],
    );
    assert_err(
        &format!("{HEADER}[[exclude]]\nmethod = \"td3\"\n"),
        None,
        &["grid is empty"],
    );
    assert_err(&format!("{HEADER}[[exclude]]\n"), None, &["empty"]);
}

#[test]
fn missing_header_fields_are_errors() {
    assert_err(
        "[sweep]\nname = \"t\"\nmethods = [\"td3\"]\nseeds = 1\n",
        Some(1),
        &["envs"],
    );
    assert_err(
        "[defaults]\ngamma = 0.9\n",
        Some(1),
        &["missing field `sweep`"],
    );
    assert_err(
        "[sweep]\nname = \"t\"\nmethods = [\"td3\", \"td3\"]\nenvs = [\"pendulum\"]\nseeds = 1\n",
        Some(3),
        &["twice"],
    );
    assert_err(
        "[sweep]\nname = \"t\"\nmethods = [\"td3\"]\nenvs = [\"pendulum\"]\nseeds = [1, 1]\n",
        Some(5),
        &["distinct"],
    );
}

#[test]
fn shipped_sweep_files_parse() {
    for entry in std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/sweeps")).unwrap() {
        let path = entry.unwrap().path();
        let sweep = savo::sweep::load(&Catalog::builtin(), &path).unwrap_or_else(|e| panic!("{e}"));
        assert!(!sweep.jobs.is_empty(), "{}", path.display());
    }
}

#[test]
fn unreadable_file_is_an_error_naming_it() {
    let e = savo::sweep::load(&Catalog::builtin(), Path::new("no/such.toml")).unwrap_err();
    assert!(
        e.to_string().starts_with("no/such.toml: cannot read"),
        "{e}"
    );
}

#[test]
fn env_and_method_tables_reach_envs_only_an_include_names() {
    let sweep = ok(&format!(
        "{HEADER}[env.recsim-100k]\nbatch_size = 8\n\
         [[include]]\nmethod = \"td3\"\nenv = \"recsim-100k\"\nseed = [0]\n"
    ));
    let extra: Vec<usize> = sweep
        .jobs
        .iter()
        .filter(|j| j.env == "recsim-100k")
        .map(|j| j.config.batch_size)
        .collect();
    assert_eq!(extra, [8]);
    assert_err(
        &format!("{HEADER}[env.recsim-500k]\nbatch_size = 8\n"),
        Some(6),
        &[
            "[env.recsim-500k] is not in [sweep] envs nor in an [[include]]",
            "landscape",
        ],
    );
}

#[test]
fn a_list_method_left_at_one_element_is_warned_about() {
    let unset = ok(
        "[sweep]\nname = \"t\"\nmethods = [\"td3\", \"savo\", \"cem\"]\nenvs = [\"pendulum\"]\nseeds = 1\n",
    );
    assert_eq!(unset.warnings.len(), 1, "{:?}", unset.warnings);
    assert!(
        unset.warnings[0].contains("savo runs with list_len = 1"),
        "{:?}",
        unset.warnings
    );
    let set = ok(
        "[sweep]\nname = \"t\"\nmethods = [\"savo\"]\nenvs = [\"pendulum\"]\nseeds = 1\n[method.savo]\nlist_len = 1\n",
    );
    assert!(
        set.warnings.is_empty(),
        "K = 1 on purpose: {:?}",
        set.warnings
    );
}

//! The report from a small database with the paper sweep's structure: every figure is written
//! (none skipped), the statistics tables hold every method, and export gives tidy rows.

// A program built on the crate chooses its allocator; this one counts each job's heap, as
// `savo-sweep` does, so `peak_job_mb` is recorded.
#[global_allocator]
static ALLOCATOR: savo::memory::CountingAllocator = savo::memory::CountingAllocator;

use plotters::style::RGBColor;
use resvg::usvg;
use savo::catalog::Catalog;
use savo::report::export::{Format, Table, export};
use savo::report::formats::{Copies, Format as FigureFormat};
use savo::report::style::is_shade_of;
use savo::report::{Band, ReportOptions, render};
use savo::store::Store;
use savo::sweep::{self, RunOptions, run_sweep};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;

/// Fig. 2 on two tasks, K variants (Fig. 4d), summarizers (8), conditioning (9), two RecSim
/// sizes (7) and Q-landscape probes (3), at budgets of a second or so per job (landscape's a few:
/// there every method learns).
const PAPER_TINY: &str = r#"
[sweep]
name = "paper-tiny"
methods = ["td3", "savo", "wolpertinger"]
envs = ["landscape", "pendulum"]
seeds = 2

[defaults]
total_steps = 400
eval_every = 200
warmup_steps = 100
batch_size = 16
eval_episodes = 2
actor_hidden = [8]
critic_hidden = [8]
summary_hidden = 8
summary_dim = 4
list_len = 2
probe_steps = [400]
probe_grid = 5

# Long enough for every method to learn on landscape: the statistics normalize by the range
# from the untrained agents' return to the best final one, which needs learning to exist.
[env.landscape]
total_steps = 2000
eval_every = 1000
warmup_steps = 500
eval_episodes = 10
batch_size = 32
actor_hidden = [32, 32]
critic_hidden = [32, 32]
actor_lr = 1e-3
critic_lr = 1e-3
probe_steps = [2000]

[env.recsim]
items = 500
[env.recsim-100k]
items = 1000

[method.td3]
list_len = 1

[[include]]
method = "savo"
env = "landscape"
list_len = 3

[[include]]
method = "savo"
env = "landscape"
summarizer = "lstm"

[[include]]
method = "savo"
env = "landscape"
conditioning = "concat"

[[include]]
method = ["td3", "savo"]
env = ["recsim", "recsim-100k"]
total_steps = 120
eval_every = 60
warmup_steps = 40
probe_steps = []
"#;

#[test]
fn every_figure_and_table_from_a_small_database() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("r.sqlite");
    let sweep = sweep::parse(
        &Catalog::builtin(),
        PAPER_TINY,
        Path::new("paper-tiny.toml"),
    )
    .unwrap();
    let report = run_sweep(
        &sweep,
        &RunOptions {
            jobs: 2,
            ..RunOptions::new(&db)
        },
    )
    .unwrap();
    assert!(report.failed.is_empty(), "{report:?}");
    let out = dir.path().join("figs");
    let figures = render(
        &Catalog::builtin(),
        &db,
        Some("paper-tiny"),
        &out,
        &ReportOptions::default(),
    )
    .unwrap();
    assert!(figures.skipped.is_empty(), "{:?}", figures.skipped);
    let names = figures.names();
    for expected in [
        "fig2_learning_curves.svg",
        "fig7_action_set_size.svg",
        "fig8_summarizers.svg",
        "fig9_conditioning.svg",
        "fig4d_compute_vs_k_landscape.svg",
        "fig4c_performance_profiles.svg",
        "q_improvement_landscape.svg",
        "actor0_landscape.svg",
        "q_landscape_landscape_savo.svg",
        "q_landscape_pendulum_savo.svg",
        "aggregates.md",
        "aggregates.csv",
        "final_returns.md",
        "verdicts.md",
        "verdicts.csv",
    ] {
        assert!(
            names.iter().any(|n| n == expected),
            "{expected} not in {names:?}"
        );
    }
    let read = |name: &str| std::fs::read_to_string(out.join(name)).unwrap();
    // index.html shows every figure written, each image a file beside it, with its caption,
    // and the tables; it loads nothing from elsewhere and runs no script.
    let index = read("index.html");
    for name in names.iter().filter(|n| n.ends_with(".svg")) {
        assert!(
            index.contains(&format!("<img src=\"{name}\"")),
            "{name} not shown"
        );
        assert!(out.join(name).exists());
    }
    assert!(index.contains("Fig. 4d: return, wall time") && index.contains("<table>"));
    // Each image's alt text says what it shows: the paper's figure, the task, the lines.
    for name in names.iter().filter(|n| n.ends_with(".svg")) {
        let alt = index
            .split_once(&format!("<img src=\"{name}\" alt=\""))
            .and_then(|(_, rest)| rest.split_once('"'))
            .map(|(alt, _)| alt)
            .unwrap_or_else(|| panic!("{name} has no alt text"));
        assert!(!alt.contains(".svg") && alt.len() > 40, "{name}: {alt}");
        let task = ["landscape", "pendulum", "recsim"]
            .iter()
            .any(|t| alt.contains(t));
        assert!(task, "{name} names no task: {alt}");
    }
    assert!(
        index.contains("<div class=\"tiles\">"),
        "one-panel figures tiled"
    );
    text_inside_canvas(&out, &names);
    one_look_per_method(&out, &names);
    // The verdict rule applied, with the permutation test beside each interval.
    assert!(
        index.contains("Verdicts: the claimant (SAVO by default) against each method"),
        "no verdicts in index.html"
    );
    let verdicts = read("verdicts.md");
    assert!(
        verdicts.contains(" | td3 | ") && verdicts.contains("(exact) |"),
        "{verdicts}"
    );
    assert!(!index.contains("<script") && !index.contains("http"));
    // Fig. 2 shows each method's main setting only; its legend names no key cem-like methods
    // do not read.
    let fig2 = read("fig2_learning_curves.svg");
    assert!(
        fig2.contains("\nsavo\n") && fig2.contains("\nwolpertinger\n"),
        "plain method names"
    );
    assert!(!fig2.contains("lstm") && !fig2.contains("list_len=3"));
    let fig4d = read("fig4d_compute_vs_k_landscape.svg");
    assert!(fig4d.contains("job peak heap (MiB)"));
    assert!(read("fig8_summarizers.svg").contains("summarizer=lstm"));
    // The landscape probes mark the proposals, and Q_1 has its baseline.
    let landscape = read("q_landscape_landscape_savo.svg");
    assert!(landscape.contains("a1") && landscape.contains("baseline"));
    let aggregates = read("aggregates.md");
    for method in [
        "| td3 |",
        "| savo |",
        "| wolpertinger |",
        "P(savo > method)",
    ] {
        assert!(aggregates.contains(method), "{method}: {aggregates}");
    }
    // SAVO ran in several settings on landscape: the table names the one it holds, the grid's.
    let taken = aggregates
        .lines()
        .find(|l| l.starts_with("On landscape a method ran in several settings"))
        .unwrap_or_else(|| panic!("no note of the groups taken: {aggregates}"));
    assert!(
        taken.contains("savo ") && taken.contains("list_len=2"),
        "{taken}"
    );
    for other in ["list_len=3", "summarizer=lstm", "conditioning=concat"] {
        assert!(!taken.contains(other), "{taken}");
    }
    // The exact mode is a different draw of the same statistics.
    let exact_out = dir.path().join("exact");
    // ... drawn with PNG and PDF copies of every SVG, which the index links.
    let options = ReportOptions {
        band: Band::Std,
        rliable_exact: true,
        copies: Copies::of(&[FigureFormat::Png, FigureFormat::Pdf]),
        ..ReportOptions::default()
    };
    let drawn = render(
        &Catalog::builtin(),
        &db,
        Some("paper-tiny"),
        &exact_out,
        &options,
    )
    .unwrap();
    let exact = std::fs::read_to_string(exact_out.join("aggregates.md")).unwrap();
    assert!(exact.contains("NumPy MT19937"));
    let names = drawn.names();
    let index = std::fs::read_to_string(exact_out.join("index.html")).unwrap();
    for svg in names.iter().filter(|n| n.ends_with(".svg")) {
        for ext in ["png", "pdf"] {
            let copy = svg.replace(".svg", &format!(".{ext}"));
            assert!(names.contains(&copy), "{copy} not written: {names:?}");
            assert!(exact_out.join(&copy).metadata().unwrap().len() > 1000);
            assert!(
                index.contains(&format!("<a href=\"{copy}\">")),
                "{copy} not linked"
            );
        }
    }

    // Export: tidy rows with the varying keys as columns.
    let store = Store::open(&db, &Catalog::builtin()).unwrap();
    let mut csv = Vec::new();
    export(
        &store,
        Some("paper-tiny"),
        Table::Evals,
        "savo",
        Format::Csv,
        &mut csv,
    )
    .unwrap();
    let csv = String::from_utf8(csv).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    for column in [
        "job_key",
        "method",
        "env",
        "seed",
        "list_len",
        "summarizer",
        "step",
        "return_mean",
    ] {
        assert!(header.contains(&column), "{column} not in {header:?}");
    }
    let evals: i64 = rusqlite::Connection::open(&db)
        .unwrap()
        .query_row("SELECT COUNT(*) FROM evals", [], |r| r.get(0))
        .unwrap();
    assert_eq!(
        csv.lines().count() as i64,
        evals + 1,
        "one row per job x step"
    );
    let mut json = Vec::new();
    export(
        &store,
        Some("paper-tiny"),
        Table::Final,
        "savo",
        Format::Json,
        &mut json,
    )
    .unwrap();
    let rows: Vec<Value> = serde_json::from_slice(&json).unwrap();
    assert_eq!(rows.len(), sweep.jobs.len(), "one row per done job");
    // A key is empty where the job's method and task do not read it.
    for row in &rows {
        let (method, env) = (
            row["method"].as_str().unwrap(),
            row["env"].as_str().unwrap(),
        );
        assert_eq!(row["summarizer"].is_null(), method != "savo", "{row}");
        assert_eq!(row["items"].is_null(), !env.starts_with("recsim"), "{row}");
    }
    assert!(
        rows.iter()
            .all(|r| r["peak_job_mb"].as_f64().unwrap() > 0.0)
    );
    let mut metrics = Vec::new();
    export(
        &store,
        None,
        Table::Metrics,
        "savo",
        Format::Csv,
        &mut metrics,
    )
    .unwrap();
    assert!(
        String::from_utf8(metrics)
            .unwrap()
            .contains(",q_improvement,")
    );
    let mut aggregates = Vec::new();
    export(
        &store,
        None,
        Table::Aggregates,
        "savo",
        Format::Csv,
        &mut aggregates,
    )
    .unwrap();
    let aggregates = String::from_utf8(aggregates).unwrap();
    assert!(aggregates.starts_with("tasks,method,runs,statistic,point,low,high"));
    assert!(aggregates.contains(",IQM,") && aggregates.contains("P(savo > method)"));
}

/// Every text of every figure, laid out by resvg in the system's sans-serif (what the PNG
/// copies and a browser on this machine use), lies inside its canvas: no title, legend or
/// tick label is cut off.
fn text_inside_canvas(out: &Path, names: &[String]) {
    let options = usvg::Options {
        fontdb: savo::report::fonts::database().unwrap(),
        ..usvg::Options::default()
    };
    for name in names.iter().filter(|n| n.ends_with(".svg")) {
        let data = std::fs::read(out.join(name)).unwrap();
        let tree = usvg::Tree::from_data(&data, &options).unwrap();
        let width = tree.size().width();
        let mut texts = Vec::new();
        texts_under(tree.root(), &mut texts);
        assert!(!texts.is_empty(), "{name}: no text laid out");
        for (text, left, right) in texts {
            assert!(
                left >= -0.5 && right <= width + 0.5,
                "{name}: {text:?} spans {left:.1}..{right:.1} of a {width} px canvas"
            );
        }
    }
}

fn texts_under(group: &usvg::Group, texts: &mut Vec<(String, f32, f32)>) {
    for node in group.children() {
        match node {
            usvg::Node::Text(text) => {
                let words: String = text.chunks().iter().map(|c| c.text()).collect();
                let bbox = text.abs_bounding_box();
                texts.push((words, bbox.left(), bbox.right()));
            }
            usvg::Node::Group(inner) => texts_under(inner, texts),
            _ => {}
        }
    }
}

/// Every legend of every figure draws each line in its method's colour (a shade of it for
/// a method's other settings), and a label has one colour in every figure it appears in.
fn one_look_per_method(out: &Path, names: &[String]) {
    let mut seen: BTreeMap<String, (RGBColor, String)> = BTreeMap::new();
    let mut checked = 0;
    for name in names.iter().filter(|n| n.ends_with(".svg")) {
        let svg = std::fs::read_to_string(out.join(name)).unwrap();
        for (label, color) in legend(&svg) {
            let method = label.split(' ').next().unwrap();
            assert!(
                is_shade_of(&Catalog::builtin(), color, method),
                "{name}: {label:?} is drawn in {color:?}, not in {method}'s colour"
            );
            let setting = label
                .trim_end_matches(" (whole list)")
                .trim_end_matches(" (actor 0 alone)")
                .to_string();
            match seen.get(&setting) {
                Some((before, other)) => assert_eq!(
                    *before, color,
                    "{setting:?} differs between {other} and {name}"
                ),
                None => {
                    seen.insert(setting, (color, name.clone()));
                }
            }
            checked += 1;
        }
    }
    assert!(
        seen.keys().any(|l| l.starts_with("savo ")) && checked > 20,
        "{checked} legend entries: {seen:?}"
    );
}

/// A legend's entries as plotters writes them: a 3 px line sample, then the label's lines
/// as consecutive texts.
fn legend(svg: &str) -> Vec<(String, RGBColor)> {
    let mut entries: Vec<(String, RGBColor)> = Vec::new();
    let (mut sample, mut open) = (None, false);
    let mut lines = svg.lines();
    while let Some(line) = lines.next() {
        if line.starts_with("<polyline") && line.contains("stroke-width=\"3\"") {
            open = false;
            sample = line
                .split_once("stroke=\"#")
                .and_then(|(_, rest)| rest.get(..6))
                .map(|hex| {
                    let byte = |i: usize| u8::from_str_radix(&hex[i..i + 2], 16).unwrap();
                    RGBColor(byte(0), byte(2), byte(4))
                });
        } else if line.starts_with("<text") {
            let words = lines.next().unwrap_or_default().trim();
            if let Some(color) = sample.take() {
                entries.push((words.to_string(), color));
                open = true;
            } else if open {
                let (label, _) = entries.last_mut().expect("an open entry");
                label.push(' ');
                label.push_str(words);
            }
        } else if !line.starts_with("</text") {
            (sample, open) = (None, false);
        }
    }
    entries
}

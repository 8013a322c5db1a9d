//! `index.html` beside the figures: each figure with a caption saying which of the paper's
//! figures it reproduces, the statistics tables as HTML, what was skipped and why, and where
//! the numbers came from (sweep, the jobs' commits, the date). Self-contained: the page links
//! only the files beside it and runs no script.

use super::Figures;
use anyhow::{Context, Result};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// What a report's index says of its origin.
pub struct Origin<'a> {
    pub db: &'a Path,
    pub sweep: Option<&'a str>,
    /// The commits the stored jobs ran on (`jobs.git_commit`).
    pub commits: Vec<String>,
}

/// Writes `out/index.html` for `figures`, returning its path.
pub fn write(out: &Path, figures: &Figures, origin: &Origin) -> Result<PathBuf> {
    let mut html = String::from(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <title>savo report</title>\n<style>\n\
         body { font-family: sans-serif; max-width: 1280px; margin: 2em auto; padding: 0 1em; }\n\
         figure { margin: 2em 0; } img { width: 100%; height: auto; border: 1px solid #ddd; }\n\
         .tiles { display: grid; grid-template-columns: repeat(auto-fit, minmax(560px, 1fr)); \
         gap: 0 2em; }\n\
         table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }\n\
         td, th { border: 1px solid #ccc; padding: 0.2em 0.5em; text-align: left; }\n\
         </style>\n</head>\n<body>\n",
    );
    let sweep = origin.sweep.unwrap_or("every sweep in the database");
    let _ = writeln!(html, "<h1>savo report: {}</h1>", escape(sweep));
    let _ = writeln!(
        html,
        "<p>From <code>{}</code>; jobs run on commit(s) {}; drawn {} by <code>savo-sweep \
         report</code>.</p>",
        escape(&origin.db.display().to_string()),
        if origin.commits.is_empty() {
            "unknown".to_string()
        } else {
            origin
                .commits
                .iter()
                .map(|c| format!("<code>{}</code>", escape(c)))
                .collect::<Vec<_>>()
                .join(", ")
        },
        today()
    );
    // Figures of several panels take the page's width; runs of one-panel figures share it
    // in tiles, a lone one taking it all.
    let names = figures.names();
    let mut in_tiles = false;
    for name in names.iter().filter(|n| n.ends_with(".svg")) {
        let shown = figures.shows.get(name);
        let tile = shown.is_some_and(|s| s.panels == 1);
        if tile != in_tiles {
            html.push_str(if tile {
                "<div class=\"tiles\">\n"
            } else {
                "</div>\n"
            });
            in_tiles = tile;
        }
        let stem = name.trim_end_matches(".svg");
        let copies: String = ["png", "pdf"]
            .iter()
            .map(|ext| format!("{stem}.{ext}"))
            .filter(|copy| names.contains(copy))
            .map(|copy| format!(", <a href=\"{0}\">{0}</a>", escape(&copy)))
            .collect();
        let described = match shown {
            Some(shown) => format!("{}. {}", caption(name), shown.what),
            None => caption(name),
        };
        let _ = writeln!(
            html,
            "<figure>\n<img src=\"{0}\" alt=\"{1}\">\n<figcaption>{1} (<code>{0}</code>{2})</figcaption>\n</figure>",
            escape(name),
            escape(&described),
            copies
        );
    }
    if in_tiles {
        html.push_str("</div>\n");
    }
    for (name, title) in [
        ("final_returns.md", "Final returns"),
        ("aggregates.md", "Aggregate statistics (rliable)"),
        (
            "verdicts.md",
            "Verdicts: the claimant (SAVO by default) against each method, settings against each other, each list against its actor 0",
        ),
    ] {
        let path = out.join(name);
        if let Ok(text) = std::fs::read_to_string(&path) {
            let _ = writeln!(html, "<h2>{title}</h2>\n{}", markdown_to_html(&text));
        }
    }
    if !figures.skipped.is_empty() {
        html.push_str("<h2>Skipped</h2>\n<ul>\n");
        for skipped in &figures.skipped {
            let _ = writeln!(html, "<li>{}</li>", escape(skipped));
        }
        html.push_str("</ul>\n");
    }
    html.push_str("</body>\n</html>\n");
    let path = out.join("index.html");
    std::fs::write(&path, html).with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// Which of the paper's figures a file reproduces, and what it shows.
pub fn caption(name: &str) -> String {
    let stem = name.trim_end_matches(".svg");
    let rest = |prefix: &str| stem.strip_prefix(prefix).map(str::to_string);
    if stem == "fig2_learning_curves" {
        "Fig. 2: evaluation return through training, every method on every task".into()
    } else if let Some(env) = rest("learning_curves_") {
        format!("Fig. 2, one panel: evaluation return through training on {env}")
    } else if let Some(env) = rest("q_improvement_") {
        format!("Fig. 4a: how much the executed proposal's Q1 exceeds a_0's, on {env}")
    } else if let Some(env) = rest("actor0_") {
        format!("Fig. 4b: each method's whole list against its actor 0 alone, on {env}")
    } else if stem == "fig4c_performance_profiles" {
        "Fig. 4c: performance profiles over the tasks (rliable), with bands".into()
    } else if let Some(env) = rest("fig4d_compute_vs_k_") {
        format!("Fig. 4d: return, wall time, parameters and memory against K, on {env}")
    } else if let Some(what) = rest("q_landscape_") {
        format!("Figs. 3, 10, 11: the critics' Q landscapes over the action space ({what})")
    } else if stem == "fig7_action_set_size" {
        "Fig. 7: evaluation return through training on RecSim, one panel per number of items".into()
    } else if stem == "fig8_summarizers" {
        "Fig. 8: SAVO's summarizers of the previous actions".into()
    } else if stem == "fig9_conditioning" {
        "Fig. 9: SAVO's conditioning on the previous actions, FiLM against concatenation".into()
    } else {
        stem.replace('_', " ")
    }
}

/// The Markdown tables (and paragraphs) of a report's `.md` file as HTML.
fn markdown_to_html(text: &str) -> String {
    let mut html = String::new();
    let mut in_table = false;
    for line in text.lines() {
        let row = line.trim();
        if row.starts_with('|') {
            let cells: Vec<&str> = row.trim_matches('|').split('|').map(str::trim).collect();
            if cells
                .iter()
                .all(|c| c.chars().all(|ch| ch == '-' || ch == ':'))
            {
                continue;
            }
            let tag = if in_table { "td" } else { "th" };
            if !in_table {
                html.push_str("<table>\n");
                in_table = true;
            }
            html.push_str("<tr>");
            for cell in cells {
                let _ = write!(html, "<{tag}>{}</{tag}>", escape(cell));
            }
            html.push_str("</tr>\n");
        } else {
            if in_table {
                html.push_str("</table>\n");
                in_table = false;
            }
            if let Some(heading) = row.strip_prefix("### ") {
                let _ = writeln!(html, "<h3>{}</h3>", escape(heading));
            } else if !row.is_empty() {
                let _ = writeln!(html, "<p>{}</p>", escape(row));
            }
        }
    }
    if in_table {
        html.push_str("</table>\n");
    }
    html
}

/// `text` safe inside HTML and SVG text and attribute values.
pub(super) fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Today's UTC date, YYYY-MM-DD (the civil calendar from days since 1970, H. Hinnant's way).
fn today() -> String {
    let days = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() / 86_400) as i64;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn captions_name_the_papers_figures() {
        assert!(caption("fig2_learning_curves.svg").starts_with("Fig. 2:"));
        assert!(
            caption("actor0_recsim.svg").contains("Fig. 4b")
                && caption("actor0_recsim.svg").contains("recsim")
        );
        assert!(caption("fig4d_compute_vs_k_hopper-hard.svg").starts_with("Fig. 4d"));
        assert!(caption("q_landscape_landscape_savo.svg").starts_with("Figs. 3, 10, 11"));
    }

    #[test]
    fn tables_become_html_and_text_is_escaped() {
        let html = markdown_to_html("Intro <b>\n\n| a | b |\n|---|---|\n| 1 | x<y |\n");
        assert_eq!(
            html,
            "<p>Intro &lt;b&gt;</p>\n<table>\n<tr><th>a</th><th>b</th></tr>\n<tr><td>1</td><td>x&lt;y</td></tr>\n</table>\n"
        );
        assert_eq!(today().len(), 10);
    }
}

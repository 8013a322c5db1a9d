//! The book and the front pages hold together: every relative link and image in README.md,
//! CHANGELOG.md, CONTRIBUTING.md and `docs/` names a file that exists, and every page under
//! `docs/` is in the book's table of contents (`docs/SUMMARY.md`), and the hand-written method
//! tables follow the registry.

mod common;

use std::path::{Path, PathBuf};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn pages() -> Vec<PathBuf> {
    let mut out: Vec<PathBuf> = ["README.md", "CHANGELOG.md", "CONTRIBUTING.md"]
        .iter()
        .map(|p| root().join(p))
        .collect();
    out.extend(common::files_under(&root().join("docs"), "md"));
    out
}

/// The text outside code blocks and code spans, where links are links.
fn prose(text: &str) -> String {
    let mut out = String::new();
    for (i, block) in text.split("```").enumerate() {
        if i % 2 == 0 {
            for (j, span) in block.split('`').enumerate() {
                if j % 2 == 0 {
                    out.push_str(span);
                }
            }
        }
    }
    out
}

/// The targets of `[text](target)` and `![alt](target)`.
fn targets(text: &str) -> Vec<String> {
    let mut found = Vec::new();
    let mut rest = text;
    while let Some(i) = rest.find("](") {
        rest = &rest[i + 2..];
        if let Some(end) = rest.find(')') {
            found.push(rest[..end].trim().to_string());
            rest = &rest[end..];
        }
    }
    found
}

#[test]
fn every_relative_link_and_image_resolves() {
    let mut broken = Vec::new();
    let pages = pages();
    for page in &pages {
        let text = prose(&std::fs::read_to_string(page).unwrap());
        for target in targets(&text) {
            let external = target.contains("://") || target.starts_with('#');
            let file = target.split('#').next().unwrap_or_default();
            if !external && !file.is_empty() && !page.parent().unwrap().join(file).exists() {
                broken.push(format!("{}: {target}", page.display()));
            }
        }
    }
    assert!(pages.len() > 20, "{} pages", pages.len());
    assert!(broken.is_empty(), "broken links:\n{}", broken.join("\n"));
}

#[test]
fn every_book_page_is_in_the_summary() {
    let docs = root().join("docs");
    let summary = std::fs::read_to_string(docs.join("SUMMARY.md")).unwrap();
    let listed = targets(&summary);
    let missing: Vec<String> = pages()
        .into_iter()
        .filter_map(|p| p.strip_prefix(&docs).ok().map(|r| r.display().to_string()))
        .filter(|r| r != "SUMMARY.md" && !listed.contains(r))
        .collect();
    assert!(
        missing.is_empty(),
        "pages missing from docs/SUMMARY.md: {missing:?}"
    );
}

/// The README's second command (`cargo test --release`) reuses the first's build
/// (`cargo run --release`): the dev-dependencies turn on no feature of a crate the program
/// builds, so no crate of burn's stack is built twice (issue 27; `Cargo.toml` names the two
/// features `tempfile` would add).
#[test]
fn the_tests_build_no_shared_crate_with_other_features() {
    let tree = |edges: &str| -> std::collections::BTreeSet<String> {
        let out = std::process::Command::new(env!("CARGO"))
            .args([
                "tree",
                "--offline",
                "--prefix",
                "none",
                "--format",
                "{p} [{f}]",
                "-e",
            ])
            .arg(edges)
            .current_dir(root())
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout)
            .lines()
            .map(|l| l.trim_end_matches(" (*)").to_string())
            .collect()
    };
    let program = tree("normal,build");
    let tests = tree("normal,build,dev");
    let name = |line: &str| line.split(" [").next().unwrap_or_default().to_string();
    let differ: Vec<String> = tests
        .iter()
        .filter(|t| program.iter().any(|p| name(p) == name(t)) && !program.contains(*t))
        .cloned()
        .collect();
    assert!(
        differ.is_empty(),
        "features the tests add to the program's crates: {differ:?}"
    );
}

/// The values of every `href="..."` and `src="..."` in `html`.
fn html_targets(html: &str) -> Vec<String> {
    let mut found = Vec::new();
    for attribute in ["href=\"", "src=\""] {
        let mut rest = html;
        while let Some(i) = rest.find(attribute) {
            rest = &rest[i + attribute.len()..];
            if let Some(end) = rest.find('"') {
                found.push(rest[..end].to_string());
                rest = &rest[end..];
            }
        }
    }
    found
}

/// `path` with its `.` and `..` components folded away.
fn normalized(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for part in path.components() {
        match part {
            std::path::Component::ParentDir => {
                out.pop();
            }
            std::path::Component::CurDir => {}
            other => out.push(other),
        }
    }
    out
}

/// `mdbook build docs` (mdbook 0.5.4, which `scripts/mdbook.sh` builds when absent) succeeds,
/// and every internal link and image of the built pages resolves: inside the book, or, for
/// the figures the pages show from `figures/`, beside it as in `book/` at the repository's
/// root (`docs/book.toml`'s build folder).
#[test]
fn the_book_builds_and_every_internal_link_and_image_resolves() {
    let script = root().join("scripts/mdbook.sh");
    let found = std::process::Command::new(&script).output().unwrap();
    assert!(
        found.status.success(),
        "no mdbook: {}",
        String::from_utf8_lossy(&found.stderr)
    );
    let mdbook = String::from_utf8(found.stdout).unwrap().trim().to_string();
    let out = tempfile::tempdir().unwrap();
    let book = out.path().join("book");
    let built = std::process::Command::new(&mdbook)
        .arg("build")
        .arg(root().join("docs"))
        .arg("--dest-dir")
        .arg(&book)
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&built.stderr);
    assert!(built.status.success(), "mdbook build failed: {log}");
    assert!(!log.contains("WARN") && !log.contains("ERROR"), "{log}");

    let mut broken = Vec::new();
    let pages = common::files_under(&book, "html");
    for page in &pages {
        // The 404 page's links are rooted at the site's address, not at the page.
        if page.file_name().is_some_and(|n| n == "404.html") {
            continue;
        }
        let html = std::fs::read_to_string(page).unwrap();
        for target in html_targets(&html) {
            let file = target.split(['#', '?']).next().unwrap_or_default();
            let external = target.contains("://")
                || ["mailto:", "data:", "javascript:"]
                    .iter()
                    .any(|s| target.starts_with(s));
            if external || file.is_empty() {
                continue;
            }
            let resolved = normalized(&page.parent().unwrap().join(file));
            let exists = match resolved.strip_prefix(out.path()) {
                Ok(rest) if resolved.starts_with(&book) => out.path().join(rest).exists(),
                Ok(rest) => root().join(rest).exists(),
                Err(_) => false,
            };
            if !exists {
                broken.push(format!("{}: {target}", page.display()));
            }
        }
    }
    assert!(pages.len() > 20, "{} pages built", pages.len());
    broken.sort();
    broken.dedup();
    assert!(
        broken.is_empty(),
        "broken in the built book:\n{}",
        broken.join("\n")
    );
}

/// The method tables of the README and of `docs/methods/index.md`, and the methods' pages in
/// the book's contents, are what `savo-sweep docs` writes from the registry (every method in
/// its order, its summary, its task flag, its page), byte for byte: a method added to the
/// registry needs no edit there.
#[test]
fn the_generated_regions_of_the_book_are_current() {
    for region in savo::cli::book_regions() {
        let page = std::fs::read_to_string(root().join(region.file)).unwrap();
        let written = region
            .write_into(&page)
            .unwrap_or_else(|| panic!("{} has no region `{}`", region.file, region.name));
        assert!(
            written == page,
            "{}'s region `{}` is stale: run `savo-sweep docs`",
            region.file,
            region.name
        );
    }
}

//! `index.html` in a real browser: headless Chromium (Debian's, which `scripts/chromium.sh`
//! installs when absent) opens a fresh report and every committed one under `figures/`, served
//! over loopback HTTP as a user's static server would. Every image must load and decode, no
//! console message may appear, no request may miss, and a screenshot of each page is kept
//! under the target folder's `tmp/browser/`. Where no Chromium can be had, this test fails:
//! it does not skip.

mod common;

use common::{finish, spawn};
use std::io::{BufRead, BufReader, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Component, Path, PathBuf};
use std::process::Command;
use std::sync::{Arc, Mutex};

/// The page that opens `page` in a frame 1280 px wide and, once everything loaded, writes
/// what it found: how many images the page has, the sources of those that did not load or
/// decode, and of those shown narrower than 560 px (too small to read).
fn check_page(page: &str) -> String {
    format!(
        r#"<!DOCTYPE html><html><body><pre id="result">pending</pre>
<iframe id="page" src="/{page}" width="1280" height="4000"></iframe>
<script>
window.addEventListener('load', () => {{
  const doc = document.getElementById('page').contentDocument;
  const images = Array.from(doc.images);
  const bad = images.filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.getAttribute('src'));
  const narrow = images.filter(i => i.getBoundingClientRect().width < 560).map(i => i.getAttribute('src'));
  document.getElementById('result').textContent = 'images=' + images.length + ' bad=' +
    bad.join(',') + ' narrow=' + narrow.join(',') + ' title=' + doc.title;
}});
</script></body></html>"#
    )
}

/// A static file server over `root` on loopback, recording each request's path and status.
struct Server {
    port: u16,
    requests: Arc<Mutex<Vec<(String, u16)>>>,
}

impl Server {
    fn start(root: PathBuf) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let port = listener.local_addr().unwrap().port();
        let requests = Arc::new(Mutex::new(Vec::new()));
        let log = requests.clone();
        std::thread::spawn(move || {
            for stream in listener.incoming().flatten() {
                let (root, log) = (root.clone(), log.clone());
                std::thread::spawn(move || serve(stream, &root, &log));
            }
        });
        Self { port, requests }
    }

    fn url(&self, path: &str) -> String {
        format!("http://127.0.0.1:{}/{path}", self.port)
    }

    /// The requests that did not get their file, the browser's own favicon probe aside.
    fn misses(&self) -> Vec<(String, u16)> {
        let log = self.requests.lock().unwrap();
        log.iter()
            .filter(|(path, status)| *status != 200 && path != "/favicon.ico")
            .cloned()
            .collect()
    }
}

fn serve(mut stream: TcpStream, root: &Path, log: &Mutex<Vec<(String, u16)>>) {
    let mut reader = BufReader::new(stream.try_clone().unwrap());
    let mut request = String::new();
    if reader.read_line(&mut request).is_err() {
        return;
    }
    // The headers: read to the blank line and drop.
    let mut line = String::new();
    while reader.read_line(&mut line).is_ok_and(|n| n > 2) {
        line.clear();
    }
    let target = request.split_whitespace().nth(1).unwrap_or("/").to_string();
    let (path, query) = target.split_once('?').unwrap_or((&target, ""));
    let (status, kind, body) = if path == "/__check" {
        let page = query.strip_prefix("page=").unwrap_or("index.html");
        (200, "text/html", check_page(page).into_bytes())
    } else {
        let relative = Path::new(path.trim_start_matches('/'));
        let inside = relative
            .components()
            .all(|c| matches!(c, Component::Normal(_)));
        match std::fs::read(root.join(relative)) {
            Ok(bytes) if inside => (200, content_type(relative), bytes),
            _ => (404, "text/plain", b"not found".to_vec()),
        }
    };
    log.lock().unwrap().push((path.to_string(), status));
    let head = format!(
        "HTTP/1.1 {status} {}\r\nContent-Type: {kind}\r\nContent-Length: {}\r\nConnection: \
         close\r\n\r\n",
        if status == 200 { "OK" } else { "Not Found" },
        body.len()
    );
    let _ = stream.write_all(head.as_bytes());
    let _ = stream.write_all(&body);
}

fn content_type(path: &Path) -> &'static str {
    match path.extension().and_then(|e| e.to_str()) {
        Some("html") => "text/html; charset=utf-8",
        Some("svg") => "image/svg+xml",
        Some("png") => "image/png",
        Some("pdf") => "application/pdf",
        _ => "text/plain; charset=utf-8",
    }
}

/// Debian's Chromium, installed by `scripts/chromium.sh` when absent.
fn chromium() -> PathBuf {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/chromium.sh");
    let out = Command::new(&script).output().unwrap();
    assert!(
        out.status.success(),
        "no Chromium for the browser test: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    PathBuf::from(String::from_utf8(out.stdout).unwrap().trim())
}

/// Headless Chromium on `url` with `args` added: its stdout and stderr. The flags are those
/// that keep it from reaching out of this closed network and from needing a sandbox as root.
fn headless(chromium: &Path, url: &str, args: &[&str]) -> (String, String) {
    let profile = tempfile::tempdir().unwrap();
    let out = Command::new(chromium)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
            "--enable-logging=stderr",
            "--v=0",
            "--virtual-time-budget=10000",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .args(args)
        .arg(url)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "chromium failed on {url}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Opens `page` (relative to the server's root): asserts every image loaded and shown at a readable width, no console
/// message and no missing file, and keeps a screenshot named `shot`. Returns the image count.
fn open(chromium: &Path, server: &Server, page: &str, shot: &str) -> usize {
    let (dom, log) = headless(
        chromium,
        &server.url(&format!("__check?page={page}")),
        &["--dump-dom"],
    );
    let result = dom
        .split_once("<pre id=\"result\">")
        .and_then(|(_, rest)| rest.split_once("</pre>"))
        .map(|(result, _)| result.to_string())
        .unwrap_or_else(|| panic!("{page}: no result in the dumped page: {dom}"));
    assert!(
        result.contains(" bad= "),
        "{page}: images that did not load: {result}"
    );
    assert!(
        result.contains(" narrow= "),
        "{page}: images shown too small to read: {result}"
    );
    assert!(result.contains("title=savo report"), "{page}: {result}");
    let console: Vec<&str> = log.lines().filter(|l| l.contains("CONSOLE")).collect();
    assert!(console.is_empty(), "{page}: console messages: {console:#?}");
    assert_eq!(
        server.misses(),
        [],
        "{page}: files the page asked for and did not get"
    );

    let shots = Path::new(env!("CARGO_TARGET_TMPDIR")).join("browser");
    std::fs::create_dir_all(&shots).unwrap();
    let png = shots.join(format!("{shot}.png"));
    let _ = std::fs::remove_file(&png);
    headless(
        chromium,
        &server.url(page),
        &[
            &format!("--screenshot={}", png.display()),
            "--window-size=1280,2400",
        ],
    );
    assert!(
        png.metadata().map_or(0, |m| m.len()) > 10_000,
        "{page}: no screenshot"
    );
    let images = result
        .strip_prefix("images=")
        .and_then(|r| r.split(' ').next())
        .unwrap();
    images.parse().unwrap()
}

#[test]
fn report_pages_load_every_image_in_a_real_browser() {
    let chromium = chromium();

    // A fresh report, with PNG and PDF copies beside its SVGs.
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("s.toml"),
        common::td3_sweep("browser", 2, 400),
    )
    .unwrap();
    finish(spawn(
        dir.path(),
        &[
            "--db",
            "r.sqlite",
            "run",
            "s.toml",
            "--report",
            "figures",
            "--format",
            "svg,png,pdf",
        ],
    ));
    let fresh = Server::start(dir.path().join("figures"));
    let images = open(&chromium, &fresh, "index.html", "fresh");
    let svgs = common::files_under(&dir.path().join("figures"), "svg").len();
    assert!(
        svgs >= 2 && images == svgs,
        "{images} images shown, {svgs} SVGs written"
    );

    // The committed pages.
    let figures = Path::new(env!("CARGO_MANIFEST_DIR")).join("figures");
    let committed = Server::start(figures.clone());
    let mut pages: Vec<String> = common::files_under(&figures, "html")
        .iter()
        .filter(|p| p.file_name().is_some_and(|n| n == "index.html"))
        .map(|p| {
            p.strip_prefix(&figures)
                .unwrap()
                .to_string_lossy()
                .into_owned()
        })
        .collect();
    pages.sort();
    assert!(!pages.is_empty(), "no committed index.html under figures/");
    for page in &pages {
        let shot = page.trim_end_matches("/index.html").replace('/', "-");
        assert!(
            open(&chromium, &committed, page, &shot) > 0,
            "{page} shows no figure"
        );
    }
}

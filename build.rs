//! Links MuJoCo from vendor/mujoco-from-scripts-provision (filled by `scripts/provision`) with an rpath, so binaries
//! and tests run without LD_LIBRARY_PATH; and records the commit the build comes from
//! (`SAVO_BUILD_COMMIT`, stored as `jobs.git_commit`).

use std::path::{Path, PathBuf};
use std::process::Command;

fn main() {
    build_commit();
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    let dir = std::env::var("MUJOCO_DYNAMIC_LINK_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|_| {
            PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap())
                .join("vendor/mujoco-from-scripts-provision/lib")
        });
    let lib = dir.join("libmujoco.so");
    println!("cargo::rerun-if-changed={}", lib.display());
    if !lib.exists() {
        panic!(
            "\n\nMuJoCo 3.17.0 is not provisioned: {} is missing.\n\
             Run `scripts/provision` once (it unpacks the PyPI wheels mujoco==3.17.0 and\n\
             gymnasium==1.4.0 into vendor/mujoco-from-scripts-provision), then build again.\n\n",
            lib.display()
        );
    }
    println!("cargo::rustc-link-arg=-Wl,-rpath,{}", dir.display());
}

/// Sets `SAVO_BUILD_COMMIT` to the commit HEAD names, with `-dirty` when the files compiled in
/// differ from it, or `unknown` outside a git checkout. The build reruns when HEAD moves or
/// those files change, so a binary always states the code it was built from, whatever tree
/// it later runs in.
fn build_commit() {
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap());
    let git = |args: &[&str]| {
        Command::new("git")
            .args(args)
            .current_dir(&manifest)
            // `status` must not refresh the index: its new mtime would rerun the next build.
            .env("GIT_OPTIONAL_LOCKS", "0")
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    let compiled = ["src", "build.rs", "Cargo.toml", "Cargo.lock"];
    for path in compiled {
        println!("cargo::rerun-if-changed={path}");
    }
    let commit = match git(&["rev-parse", "--short=12", "HEAD"]) {
        Some(head) => {
            // What HEAD resolves through: a missing path would rerun every build, so only
            // the existing ones are watched.
            let mut watched = vec!["HEAD".to_string(), "packed-refs".to_string()];
            watched.extend(git(&["symbolic-ref", "-q", "HEAD"]));
            for name in watched {
                if let Some(path) = git(&["rev-parse", "--git-path", &name]) {
                    let path = manifest.join(path);
                    if Path::new(&path).exists() {
                        println!("cargo::rerun-if-changed={}", path.display());
                    }
                }
            }
            let mut status = vec!["status", "--porcelain", "--untracked-files=no", "--"];
            status.extend(compiled);
            match git(&status) {
                Some(changes) if !changes.is_empty() => format!("{head}-dirty"),
                _ => head,
            }
        }
        None => "unknown".into(),
    };
    println!("cargo::rustc-env=SAVO_BUILD_COMMIT={commit}");
}

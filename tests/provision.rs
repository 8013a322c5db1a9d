//! `scripts/provision`: offline it says what is missing and how to point at existing copies;
//! pointed at existing copies it installs from them. Run on a copy of the script in a scratch
//! folder, so the real vendor/ is never touched.

use std::path::{Path, PathBuf};
use std::process::Command;

const VENDOR: &str = "vendor/mujoco-from-scripts-provision";

fn scratch_copy() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("scripts")).unwrap();
    let script = dir.path().join("scripts/provision");
    std::fs::copy(
        concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/provision"),
        &script,
    )
    .unwrap();
    (dir, script)
}

fn run(script: &Path, env: &[(&str, &str)]) -> (bool, String) {
    let mut command = Command::new("bash");
    command
        .arg(script)
        .env_remove("SAVO_WHEELS")
        .env_remove("SAVO_MUJOCO_LIB")
        .env_remove("SAVO_GYM_ASSETS");
    for (k, v) in env {
        command.env(k, v);
    }
    let out = command.output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

#[test]
fn an_unreachable_registry_is_explained() {
    let (dir, script) = scratch_copy();
    let wheels = tempfile::tempdir().unwrap();
    let (ok, err) = run(
        &script,
        &[
            ("SAVO_WHEELS", wheels.path().to_str().unwrap()),
            ("PIP_INDEX_URL", "http://127.0.0.1:9/simple"),
            ("PIP_RETRIES", "0"),
            ("PIP_TIMEOUT", "1"),
        ],
    );
    assert!(!ok);
    assert!(
        err.contains("could not download the wheels mujoco==3.17.0 and gymnasium==1.4.0"),
        "{err}"
    );
    assert!(
        err.contains("Missing: vendor/mujoco-from-scripts-provision/lib/libmujoco.so.3.17.0"),
        "{err}"
    );
    assert!(
        err.contains("SAVO_WHEELS=DIR") && err.contains("SAVO_MUJOCO_LIB=FILE SAVO_GYM_ASSETS=DIR"),
        "{err}"
    );
    assert!(!dir.path().join(VENDOR).join("lib/libmujoco.so").exists());
}

#[test]
fn existing_copies_are_installed_and_a_second_run_is_a_no_op() {
    let real = Path::new(env!("CARGO_MANIFEST_DIR")).join(VENDOR);
    let (dir, script) = scratch_copy();
    let lib = real.join("lib/libmujoco.so.3.17.0");
    let assets = real.join("assets");
    let env = [
        ("SAVO_MUJOCO_LIB", lib.to_str().unwrap()),
        ("SAVO_GYM_ASSETS", assets.to_str().unwrap()),
    ];
    let (ok, err) = run(&script, &env);
    assert!(ok, "{err}");
    let installed = dir.path().join(VENDOR);
    assert_eq!(
        std::fs::read(installed.join("lib/libmujoco.so")).unwrap(),
        std::fs::read(&lib).unwrap()
    );
    assert!(installed.join("assets/walker2d_v5.xml").exists());
    let (ok, err) = run(&script, &[]);
    assert!(ok && err.is_empty(), "already provisioned: {err}");
}

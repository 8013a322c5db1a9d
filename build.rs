//! Links MuJoCo from vendor/mujoco-from-scripts-provision (filled by `scripts/provision`) with an rpath, so binaries
//! and tests run without LD_LIBRARY_PATH.

use std::path::PathBuf;

fn main() {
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

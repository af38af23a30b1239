//! Fails early, with the fix, when `deploy/rlhps setup` has not provided MuJoCo 3.17.0.
use std::path::PathBuf;

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    let dir = std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR").map(PathBuf::from);
    let lib = dir.as_ref().map(|d| d.join("libmujoco.so.3.17.0"));
    match lib {
        Some(lib) if lib.is_file() => println!("cargo::rerun-if-changed={}", lib.display()),
        _ => panic!(
            "MuJoCo 3.17.0 is not set up (looked for {:?}): run `deploy/rlhps setup`, \
             which takes libmujoco.so.3.17.0 and the Gymnasium models from PyPI into .deps/",
            lib
        ),
    }
}

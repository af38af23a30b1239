//! The house rules, checked on the workspace's own sources and binaries (issue 22): no Rust
//! source file over 800 lines; no import circle between the top-level modules of a crate (its
//! non-test code); the experiment crate's robots and teacher presets are the processes' own; the
//! labeler options `deploy/rlhps swap-labeler` passes on are exactly the ones `rlhps-labeler`
//! takes.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use rlhps_tests::util::bin;

/// Lines a source file may have.
const MAX_LINES: usize = 800;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The workspace's member crates (folders with a Cargo.toml and src/).
fn crates() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(repo())
        .unwrap()
        .filter_map(|e| Some(e.ok()?.path()))
        .filter(|p| p.join("Cargo.toml").is_file() && p.join("src").is_dir())
        .filter(|p| !p.ends_with("target"))
        .collect();
    v.sort();
    v
}

/// Every `.rs` file under `dir`.
fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

#[test]
fn no_source_file_is_over_800_lines() {
    let mut files = Vec::new();
    for c in crates() {
        rust_files(&c.join("src"), &mut files);
        rust_files(&c.join("tests"), &mut files);
        rust_files(&c.join("benches"), &mut files);
    }
    assert!(files.len() > 50, "found only {} source files", files.len());
    let long: Vec<String> = files
        .iter()
        .filter_map(|f| {
            let n = std::fs::read_to_string(f).ok()?.lines().count();
            (n > MAX_LINES).then(|| format!("{} ({n} lines)", f.display()))
        })
        .collect();
    assert!(
        long.is_empty(),
        "split these by job (each module one job): {long:?}"
    );
}

/// A crate's top-level module -> the top-level modules its non-test, non-comment code names
/// through `crate::`.
fn module_graph(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mut files = Vec::new();
    rust_files(src, &mut files);
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for f in files {
        let rel = f.strip_prefix(src).unwrap();
        let first = rel
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_string_lossy();
        if first == "bin" || rel == Path::new("lib.rs") || rel == Path::new("main.rs") {
            continue;
        }
        let module = first.trim_end_matches(".rs").to_string();
        let text = std::fs::read_to_string(&f).unwrap();
        let code = text.split("#[cfg(test)]").next().unwrap_or("");
        let deps = g.entry(module.clone()).or_default();
        for line in code.lines().filter(|l| !l.trim_start().starts_with("//")) {
            for (i, _) in line.match_indices("crate::") {
                let name: String = line[i + 7..]
                    .chars()
                    .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                    .collect();
                if !name.is_empty() && name != module {
                    deps.insert(name);
                }
            }
        }
    }
    g
}

/// A circle in `g`, if there is one (depth-first search, the path of grey nodes).
fn circle(g: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        v: &str,
        g: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        path: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(v.to_string(), 1);
        path.push(v.to_string());
        for w in g
            .get(v)
            .into_iter()
            .flatten()
            .filter(|w| g.contains_key(*w))
        {
            match state.get(w.as_str()) {
                Some(1) => {
                    let start = path.iter().position(|p| p == w).unwrap();
                    let mut c = path[start..].to_vec();
                    c.push(w.clone());
                    return Some(c);
                }
                Some(_) => {}
                None => {
                    if let Some(c) = visit(w, g, state, path) {
                        return Some(c);
                    }
                }
            }
        }
        path.pop();
        state.insert(v.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for v in g.keys() {
        if !state.contains_key(v)
            && let Some(c) = visit(v, g, &mut state, &mut Vec::new())
        {
            return Some(c);
        }
    }
    None
}

#[test]
fn the_circle_finder_finds_a_planted_circle_and_none_in_a_tree() {
    let g = |edges: &[(&str, &str)]| {
        let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for (a, b) in edges {
            g.entry(a.to_string()).or_default().insert(b.to_string());
            g.entry(b.to_string()).or_default();
        }
        g
    };
    assert_eq!(circle(&g(&[("a", "b"), ("b", "c"), ("a", "c")])), None);
    let c = circle(&g(&[("a", "b"), ("b", "c"), ("c", "a"), ("c", "d")])).unwrap();
    assert_eq!(c.first(), c.last());
    assert_eq!(c.len(), 4, "{c:?}");
}

#[test]
fn no_crate_has_an_import_circle_between_its_modules() {
    let mut seen = 0;
    for c in crates() {
        let g = module_graph(&c.join("src"));
        seen += g.len();
        if let Some(circle) = circle(&g) {
            panic!(
                "{}: the modules {} import each other in a circle; move what they share into a \
                 module of its own",
                c.display(),
                circle.join(" -> ")
            );
        }
    }
    assert!(seen > 40, "found only {seen} modules");
}

#[test]
fn the_experiment_names_the_processes_robots_and_teachers() {
    let robots: Vec<&str> = rlhps_run::robot::Robot::ALL
        .iter()
        .map(|r| r.name())
        .collect();
    assert_eq!(rlhps_experiment::grid::ROBOTS.to_vec(), robots);
    let presets: Vec<&str> = rlhps_run::teacher::TeacherPreset::ALL
        .iter()
        .map(|p| p.name())
        .collect();
    assert_eq!(rlhps_experiment::grid::TEACHER_PRESETS.to_vec(), presets);
    // Every preset the experiment accepts names a condition the labeler runs.
    for p in presets {
        let c = rlhps_experiment::grid::Condition::parse(&format!("rlhps-1400-{p}")).unwrap();
        let fields = c.config_fields();
        assert_eq!(fields["labeler"]["teacher"]["preset"].as_str(), Some(p));
    }
}

/// The `--long` options in a text.
fn long_options(text: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for (i, _) in text.match_indices("--") {
        let name: String = text[i + 2..]
            .chars()
            .take_while(|c| c.is_ascii_lowercase() || *c == '-')
            .collect();
        if name.len() > 1 && !name.ends_with('-') {
            out.insert(format!("--{name}"));
        }
    }
    out
}

#[test]
fn swap_labeler_passes_on_exactly_the_labelers_options() {
    let help = std::process::Command::new(bin("rlhps-labeler"))
        .arg("--help")
        .output()
        .expect("rlhps-labeler --help");
    assert!(help.status.success());
    let mut labeler = long_options(&String::from_utf8_lossy(&help.stdout));
    // Not for a swap: the run folder and the token are the run's, help and version are clap's.
    for own in ["--run", "--token", "--help", "--version"] {
        assert!(labeler.remove(own), "rlhps-labeler lost {own}");
    }
    let script = std::fs::read_to_string(repo().join("deploy/rlhps")).unwrap();
    let body = script
        .split("swap_labeler() {")
        .nth(1)
        .and_then(|s| s.split("\n}\n").next())
        .expect("deploy/rlhps has swap_labeler");
    // The options of its argument loop: the case patterns before `)`.
    let mut swap = BTreeSet::new();
    for line in body.lines() {
        let l = line.trim_start();
        if l.starts_with("--")
            && let Some((pattern, _)) = l.split_once(')')
        {
            swap.extend(pattern.split('|').map(|o| o.trim().to_string()));
        }
    }
    assert!(swap.len() > 10, "parsed {swap:?}");
    assert_eq!(
        labeler, swap,
        "deploy/rlhps swap-labeler and rlhps-labeler disagree on the labeler's options"
    );
}

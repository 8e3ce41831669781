//! The crates' one-way arrows (docs/ARCHITECTURE.md): each library may use only
//! the crates above it, and none pulls in the command-line or plotting stack that
//! the design keeps at the edge. Read from `cargo tree`, so a dependency that
//! comes back through any path fails here.

use std::collections::BTreeSet;
use std::process::Command;

/// The normal (non-dev) dependencies of `package`, every depth, by crate name.
fn dependencies(package: &str) -> BTreeSet<String> {
    let out = Command::new(env!("CARGO"))
        .args([
            "tree",
            "--offline",
            "--quiet",
            "-p",
            package,
            "-e",
            "normal",
            "--prefix",
            "none",
            "--format",
            "{p}",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cargo runs");
    assert!(
        out.status.success(),
        "cargo tree -p {package}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .filter(|name| *name != package)
        .map(str::to_string)
        .collect()
}

/// Crates no library may depend on: the CLI's and the figures' stacks.
const EDGE_ONLY: &[&str] = &["clap", "anyhow", "indicatif"];

#[test]
fn each_crate_uses_only_the_crates_above_it() {
    let rules: &[(&str, &[&str])] = &[
        (
            "embedmatch-core",
            &[
                "candle-core",
                "candle-nn",
                "candle-transformers",
                "plotters",
                "embedmatch-embed",
                "embedmatch-online",
                "embedmatch-sim",
                "embedmatch-viz",
            ],
        ),
        (
            "embedmatch-embed",
            &[
                "plotters",
                "embedmatch-online",
                "embedmatch-sim",
                "embedmatch-viz",
            ],
        ),
        (
            "embedmatch-online",
            &["plotters", "embedmatch-sim", "embedmatch-viz"],
        ),
        ("embedmatch-sim", &["plotters", "embedmatch-viz"]),
        ("embedmatch-viz", &[]),
    ];
    let mut broken = Vec::new();
    for (package, forbidden) in rules {
        let deps = dependencies(package);
        for f in forbidden.iter().chain(EDGE_ONLY) {
            if deps.contains(*f) {
                broken.push(format!("{package} depends on {f}"));
            }
        }
    }
    assert!(broken.is_empty(), "{}", broken.join("; "));
    // The check reads real trees: core does use the geo and field stack.
    assert!(dependencies("embedmatch-core").contains("proj4rs"));
    assert!(dependencies("embedmatch-embed").contains("candle-core"));
}

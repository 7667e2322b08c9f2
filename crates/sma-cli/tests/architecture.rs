//! `docs/architecture.md` stays true: its dependency table against `cargo
//! metadata` of the workspace, the firmware and the fuzz targets, and its
//! "one implementation" table against the items it names.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn doc() -> String {
    std::fs::read_to_string(root().join("docs/architecture.md")).expect("docs/architecture.md")
}

/// The rows of the markdown table whose header starts with `header`.
fn table(text: &str, header: &str) -> Vec<Vec<String>> {
    let mut lines = text.lines().skip_while(|l| !l.starts_with(header));
    assert!(lines.next().is_some(), "no table headed {header:?}");
    lines
        .skip(1) // the |---| line
        .take_while(|l| l.starts_with('|'))
        .map(|l| {
            l.trim_matches('|')
                .split('|')
                .map(|c| c.trim().to_string())
                .collect()
        })
        .collect()
}

/// The `backticked` names of a cell.
fn ticked(cell: &str) -> Vec<String> {
    cell.split('`')
        .skip(1)
        .step_by(2)
        .map(str::to_string)
        .collect()
}

/// Each package of the workspace at `manifest` with its dependencies other
/// than dev-dependencies.
fn packages(manifest: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args([
            "metadata",
            "--format-version",
            "1",
            "--no-deps",
            "--offline",
        ])
        .arg("--manifest-path")
        .arg(manifest)
        .output()
        .expect("cargo metadata runs");
    assert!(
        out.status.success(),
        "cargo metadata {}: {}",
        manifest.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).expect("metadata JSON");
    meta["packages"]
        .as_array()
        .expect("packages")
        .iter()
        .map(|p| {
            let deps = p["dependencies"]
                .as_array()
                .expect("dependencies")
                .iter()
                .filter(|d| d["kind"].as_str() != Some("dev"))
                .map(|d| d["name"].as_str().expect("name").to_string())
                .collect();
            (p["name"].as_str().expect("name").to_string(), deps)
        })
        .collect()
}

#[test]
fn the_dependency_table_is_what_cargo_metadata_says() {
    let mut actual = BTreeMap::new();
    for manifest in ["Cargo.toml", "firmware/Cargo.toml", "fuzz/Cargo.toml"] {
        actual.extend(packages(&root().join(manifest)));
    }
    let rows = table(&doc(), "| package | project crates |");
    let mut documented = BTreeSet::new();
    for row in &rows {
        let name = ticked(&row[0]).pop().expect("a package name");
        let deps = actual
            .get(&name)
            .unwrap_or_else(|| panic!("docs/architecture.md names {name}, which is no package"));
        let project: BTreeSet<String> = ticked(&row[1]).into_iter().collect();
        let real: BTreeSet<String> = deps
            .iter()
            .filter(|d| d.starts_with("sma-"))
            .cloned()
            .collect();
        assert_eq!(project, real, "{name}: the project crates it depends on");
        for other in ticked(&row[2]) {
            assert!(
                deps.contains(&other),
                "{name}: the table says it depends on {other}; its Cargo.toml does not"
            );
        }
        documented.insert(name);
    }
    let all: BTreeSet<String> = actual.keys().cloned().collect();
    assert_eq!(documented, all, "every package has a row");
}

/// Whether the crate at `src` declares `name` (an item, a module, a method,
/// or a re-export).
fn declares(src: &Path, name: &str) -> bool {
    let kinds = [
        "fn", "struct", "enum", "const", "trait", "type", "mod", "static",
    ];
    let mut stack = vec![src.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).expect("source dir") {
            let path = entry.expect("entry").path();
            if path.is_dir() {
                stack.push(path);
                continue;
            }
            if path.extension().is_none_or(|e| e != "rs") {
                continue;
            }
            let text = std::fs::read_to_string(&path).expect("source");
            for line in text.lines() {
                let l = line.trim_start();
                let Some(rest) = l
                    .strip_prefix("pub ")
                    .or_else(|| l.strip_prefix("pub(crate) "))
                else {
                    continue;
                };
                let rest = rest.strip_prefix("async ").unwrap_or(rest);
                for k in kinds {
                    if let Some(after) = rest.strip_prefix(k).and_then(|r| r.strip_prefix(' ')) {
                        let ident: String = after
                            .chars()
                            .take_while(|c| c.is_alphanumeric() || *c == '_')
                            .collect();
                        if ident == name {
                            return true;
                        }
                    }
                }
                if rest.starts_with("use ")
                    && rest
                        .split(|c: char| !(c.is_alphanumeric() || c == '_'))
                        .any(|w| w == name)
                {
                    return true;
                }
            }
        }
    }
    false
}

#[test]
fn the_one_implementation_table_names_items_that_exist() {
    let rows = table(&doc(), "| what | where | used by |");
    assert!(rows.len() >= 10, "the table is there");
    let mut checked = 0;
    for row in &rows {
        for path in ticked(&row[1]) {
            let mut segments = path.split("::");
            let krate = segments.next().expect("a crate");
            let Some(dir) = krate.strip_prefix("sma_") else {
                continue;
            };
            let src = root().join(format!("crates/sma-{}/src", dir.replace('_', "-")));
            assert!(src.is_dir(), "{path}: no crate {krate}");
            for name in segments {
                assert!(
                    declares(&src, name),
                    "docs/architecture.md names {path}, but {krate} declares no {name}"
                );
            }
            checked += 1;
        }
    }
    assert!(checked >= 20, "{checked} paths checked");
    // The check can fail: a name that is not there is found missing.
    assert!(!declares(
        &root().join("crates/sma-session/src"),
        "no_such_workflow"
    ));
}

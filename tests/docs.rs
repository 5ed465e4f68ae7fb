//! The docs stay true to the code: the operator table of `docs/architecture.md` is the registry's,
//! every decision is in the index of `docs/decisions.md`, and nothing in the repository points at
//! a place outside it or at the tracker's numbers.

use std::fs;
use std::path::{Path, PathBuf};

use cellflow_cli::{builtin_registry, operator_table};
use cellflow_tests::repo_root;

const TABLE_BEGIN: &str = "<!-- operator table: `cellflow ops --format markdown` -->\n";
const TABLE_END: &str = "<!-- end of operator table -->";

/// **Invariant:** `docs/architecture.md` lists every operator with the file that declares it, as
/// the registry says (regenerate with `cellflow ops --format markdown`).
#[test]
fn the_operator_table_is_the_registrys() {
    let doc = fs::read_to_string(repo_root().join("docs/architecture.md")).unwrap();
    let start = doc.find(TABLE_BEGIN).expect("the operator table's opening marker") + TABLE_BEGIN.len();
    let end = doc[start..].find(TABLE_END).expect("the operator table's closing marker") + start;
    let expected = operator_table(&builtin_registry());
    assert!(
        doc[start..end] == expected,
        "docs/architecture.md's operator table is stale; replace it with `cellflow ops --format markdown`:\n{expected}"
    );
}

/// **Invariant:** every section of `docs/decisions.md` is listed in its index by crate.
#[test]
fn every_decision_is_in_the_index() {
    let doc = fs::read_to_string(repo_root().join("docs/decisions.md")).unwrap();
    let (_, after_index) = doc.split_once("\n## Index\n").expect("an `## Index` section");
    let (index, body) = after_index.split_once("\n## ").expect("sections after the index");
    let sections: Vec<&str> =
        std::iter::once(body).chain(body.split("\n## ").skip(1)).map(|s| s.lines().next().unwrap().trim()).collect();
    assert!(sections.len() > 20, "found {} sections", sections.len());
    let missing: Vec<&&str> = sections.iter().filter(|title| !index.contains(&format!("[{title}]"))).collect();
    assert!(missing.is_empty(), "sections missing from the index of docs/decisions.md: {missing:#?}");
}

fn text_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if path.is_dir() {
            // Build output, git, bundled data and model weights are not prose or code.
            if !matches!(name.as_str(), "target" | ".git" | "data" | "fixtures" | "node_modules" | ".venv" | "venv") {
                text_files(&path, out);
            }
        } else if ["rs", "md", "yaml", "yml", "toml", "py", "sh", "txt"]
            .iter()
            .any(|e| name.ends_with(&format!(".{e}")))
            || name == "run"
        {
            out.push(path);
        }
    }
}

/// **Invariant:** code and docs stand on their own: no tracker numbers, no paths of
/// one machine or of material outside the repository.
#[test]
fn nothing_points_outside_the_repository() {
    let mut files = Vec::new();
    text_files(&repo_root(), &mut files);
    assert!(files.len() > 100, "found {} files", files.len());
    // Built from pieces so that this file does not match itself.
    let issue = ["iss", "ue "].concat();
    let outside = [["../", "shared/"].concat(), ["DESIGN", ".md"].concat(), ["/work", "/"].concat()];
    let mut found = Vec::new();
    for file in &files {
        let Ok(text) = fs::read_to_string(file) else { continue };
        let relative = file.strip_prefix(repo_root()).unwrap().display().to_string();
        for (n, line) in text.lines().enumerate() {
            let lower = line.to_lowercase();
            let numbered = lower
                .match_indices(&issue)
                .any(|(i, m)| lower[i + m.len()..].trim_start_matches('#').starts_with(|c: char| c.is_ascii_digit()));
            if numbered || outside.iter().any(|o| line.contains(o.as_str())) {
                found.push(format!("{relative}:{}: {}", n + 1, line.trim()));
            }
        }
    }
    assert!(found.is_empty(), "references to the tracker or outside the repository:\n  {}", found.join("\n  "));
}

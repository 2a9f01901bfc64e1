//! The documentation's examples load: every ```toml block of README.md and every file in
//! campaigns/ passes the loader it is written for.
//!
//! A block with a `[campaign]` table is a campaign file and must pass `adaptmc validate`; a
//! block of `[[gate]]` tables alone is a rules file and must pass `adaptmc gate --rules` (the
//! rules are loaded, resolved and evaluated on a small run of the paper campaign, which has
//! every metric a rule can name, delay margins included). A block that is neither cannot stand
//! alone and says so with the info string ```toml fragment; it is skipped.

use std::path::Path;

use crate::support::{adaptmc, run_campaign};

/// A fenced code block of a Markdown file.
struct Block {
    /// The line of its opening fence, from 1.
    line: usize,
    /// The words after the opening fence: "toml", "toml fragment".
    info: Vec<String>,
    text: String,
}

/// The fenced code blocks of `markdown`, in order.
fn blocks(markdown: &str) -> Vec<Block> {
    let mut found = Vec::new();
    let mut open: Option<Block> = None;
    for (i, line) in markdown.lines().enumerate() {
        let Some(info) = line.trim_start().strip_prefix("```") else {
            if let Some(block) = &mut open {
                block.text.push_str(line);
                block.text.push('\n');
            }
            continue;
        };
        match open.take() {
            Some(block) => found.push(block),
            None => {
                open = Some(Block {
                    line: i + 1,
                    info: info.split_whitespace().map(str::to_string).collect(),
                    text: String::new(),
                })
            }
        }
    }
    assert!(open.is_none(), "README.md ends inside a code block");
    found
}

fn validates(path: &Path) {
    let out = adaptmc(&["validate", path.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "adaptmc validate {}:\n{}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn blocks_are_found_with_their_info_strings() {
    let markdown =
        "text\n```toml\n[campaign]\n```\n\n```\nplain\n```\n```toml fragment\nx = 1\n```\n";
    let found = blocks(markdown);
    assert_eq!(found.len(), 3);
    assert_eq!((found[0].line, found[0].text.as_str()), (2, "[campaign]\n"));
    assert_eq!(found[0].info, ["toml"]);
    assert!(found[1].info.is_empty());
    assert_eq!(found[2].info, ["toml", "fragment"]);
}

#[test]
fn every_toml_block_of_the_readme_loads_as_what_it_is() {
    let readme = std::fs::read_to_string("README.md").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut run = None;
    let mut checked = 0;
    for block in blocks(&readme) {
        let at = format!("README.md:{}", block.line);
        if block.info.first().map(String::as_str) != Some("toml")
            || block.info.iter().any(|w| w == "fragment")
        {
            continue;
        }
        let table: toml::Table = toml::from_str(&block.text)
            .unwrap_or_else(|e| panic!("{at}: not TOML; mark a fragment ```toml fragment\n{e}"));
        let path = dir.path().join(format!("readme-{}.toml", block.line));
        std::fs::write(&path, &block.text).unwrap();
        if table.contains_key("campaign") {
            validates(&path);
        } else if table.keys().all(|k| k == "gate") && !table.is_empty() {
            let run = run.get_or_insert_with(|| {
                run_campaign(
                    "campaigns/paper.toml",
                    &dir.path().join("paper"),
                    &["--samples", "2"],
                )
            });
            let run = run.to_str().unwrap();
            let rules = path.to_str().unwrap();
            let o = adaptmc(&["gate", run, "--rules", rules, "--baseline", run]);
            let stderr = String::from_utf8_lossy(&o.stderr);
            // 0 or 1 are verdicts (two scenarios decide little); 2 is an error.
            assert!(
                matches!(o.status.code(), Some(0 | 1)) && stderr.is_empty(),
                "{at}: adaptmc gate --rules: {:?}\n{stderr}",
                o.status
            );
        } else {
            panic!(
                "{at}: a ```toml block that is neither a campaign nor a rules file; mark it \
                 ```toml fragment if it cannot stand alone"
            );
        }
        checked += 1;
    }
    assert!(
        checked >= 2,
        "only {checked} TOML blocks checked in README.md"
    );
}

#[test]
fn every_shipped_campaign_validates() {
    let list = |dir: &str| -> Vec<std::path::PathBuf> {
        std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect()
    };
    // campaigns/plants/ holds the plant speed comparison's campaigns (bench/plant-speed.sh).
    let mut files: Vec<_> = list("campaigns")
        .into_iter()
        .filter(|f| !f.ends_with("plants"))
        .chain(list("campaigns/plants"))
        .collect();
    files.sort();
    assert!(files.len() >= 4, "{files:?}");
    for file in files {
        assert_eq!(
            file.extension().and_then(|e| e.to_str()),
            Some("toml"),
            "{}: campaigns/ holds campaign files only",
            file.display()
        );
        validates(&file);
    }
}

//! The documentation's examples load and run: every ```toml block of README.md and docs/ and
//! every file in campaigns/ passes the loader it is written for, and every shell example of
//! the README prints what the README shows.
//!
//! A block with a `[campaign]` table is a campaign file and must pass `adaptmc validate`; a
//! block of `[[gate]]` tables alone is a rules file and must pass `adaptmc gate --rules` (the
//! rules are loaded, resolved and evaluated on a small run of the paper campaign, which has
//! every metric a rule can name, delay margins included). A block that is neither cannot stand
//! alone and says so with the info string ```toml fragment; it is skipped.

use std::path::Path;
use std::process::Command;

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
    assert!(open.is_none(), "a Markdown file ends inside a code block");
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

/// README.md and the pages of docs/, each with its text.
fn documents() -> Vec<(String, String)> {
    let mut files = vec!["README.md".to_string()];
    for entry in std::fs::read_dir("docs").unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "md") {
            files.push(path.to_str().unwrap().to_string());
        }
    }
    files.sort();
    files
        .into_iter()
        .map(|f| {
            let text = std::fs::read_to_string(&f).unwrap();
            (f, text)
        })
        .collect()
}

#[test]
fn every_toml_block_of_the_documents_loads_as_what_it_is() {
    let dir = tempfile::tempdir().unwrap();
    let mut run = None;
    let mut checked = 0;
    let all: Vec<(String, Block)> = documents()
        .into_iter()
        .flat_map(|(file, text)| blocks(&text).into_iter().map(move |b| (file.clone(), b)))
        .collect();
    for (file, block) in all {
        let at = format!("{file}:{}", block.line);
        if block.info.first().map(String::as_str) != Some("toml")
            || block.info.iter().any(|w| w == "fragment")
        {
            continue;
        }
        let table: toml::Table = toml::from_str(&block.text)
            .unwrap_or_else(|e| panic!("{at}: not TOML; mark a fragment ```toml fragment\n{e}"));
        let path = dir.path().join(format!("block-{checked}.toml"));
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
        checked >= 4,
        "only {checked} TOML blocks checked in README.md and docs/"
    );
}

/// `line` with what changes from run to run masked: time stamps of run directories, rates,
/// durations and thread counts.
fn masked(line: &str) -> String {
    let mut words: Vec<String> = line.split(' ').map(mask_stamps).collect();
    for i in 0..words.len() {
        let next = words.get(i + 1).map_or("", String::as_str);
        let volatile = next.starts_with("runs/s")
            || (i > 0 && ["in", "ETA"].contains(&words[i - 1].as_str()) && next.starts_with('s'))
            || (i > 0 && words[i - 1] == "on" && next.starts_with("thread"));
        if volatile && words[i].trim_start_matches('(').parse::<f64>().is_ok() {
            words[i] = "#".into();
        }
    }
    words.join(" ").trim_end().to_string()
}

/// `word` with every run-directory time stamp (20261221T220738.110Z) as `<stamp>`.
fn mask_stamps(word: &str) -> String {
    let shape = "dddddddddTdddddd.dddZ";
    let fits = |s: &[u8]| {
        s.len() >= shape.len() - 1
            && shape[1..].bytes().zip(s).all(|(want, got)| match want {
                b'd' => got.is_ascii_digit(),
                _ => want == *got,
            })
    };
    let bytes = word.as_bytes();
    let (mut out, mut i) = (String::new(), 0);
    while i < bytes.len() {
        if fits(&bytes[i..]) {
            out.push_str("<stamp>");
            i += shape.len() - 1;
        } else {
            out.push(bytes[i] as char);
            i += 1;
        }
    }
    out
}

#[test]
fn masks_hide_what_changes_between_runs() {
    assert_eq!(
        masked("300 runs in 2.3 s on 2 threads (130 runs/s)  "),
        "300 runs in # s on # threads # runs/s)"
    );
    assert_eq!(
        masked("results: results/smoke/20261221T220738.110Z"),
        "results: results/smoke/<stamp>"
    );
    assert_eq!(
        masked("100%), 137 runs/s, ETA 0 s"),
        "100%), # runs/s, ETA # s"
    );
    assert_eq!(masked("ocm-cov  50  0.0000"), "ocm-cov  50  0.0000");
}

/// The shell examples of a Markdown text: each `$ adaptmc ...` line of a ```console block,
/// with the lines shown below it (a line `...` stands for lines left out).
fn shell_examples(markdown: &str) -> Vec<(usize, String, Vec<String>)> {
    let mut found: Vec<(usize, String, Vec<String>)> = Vec::new();
    for block in blocks(markdown)
        .into_iter()
        .filter(|b| b.info == ["console"])
    {
        for (i, line) in block.text.lines().enumerate() {
            match line.strip_prefix("$ ") {
                Some(command) => found.push((block.line + 1 + i, command.into(), Vec::new())),
                None => found
                    .last_mut()
                    .expect("a console block starts with a $ command")
                    .2
                    .push(line.into()),
            }
        }
    }
    found
}

#[test]
fn every_shell_example_of_the_readme_prints_what_it_shows() {
    let readme = std::fs::read_to_string("README.md").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let copied = Command::new("cp")
        .args(["-r", "campaigns"])
        .arg(dir.path())
        .status()
        .unwrap();
    assert!(copied.success());
    let examples = shell_examples(&readme);
    assert!(examples.len() >= 5, "{} shell examples", examples.len());
    for (line, command, shown) in examples {
        let at = format!("README.md:{line}: $ {command}");
        let args: Vec<&str> = command.split_whitespace().collect();
        assert_eq!(
            args[0], "adaptmc",
            "{at}: the README's examples run adaptmc"
        );
        let out = Command::new(env!("CARGO_BIN_EXE_adaptmc"))
            .args(&args[1..])
            .current_dir(dir.path())
            .output()
            .unwrap();
        let printed = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stderr),
            String::from_utf8_lossy(&out.stdout)
        );
        assert!(out.status.success(), "{at}: {:?}\n{printed}", out.status);
        let printed: Vec<String> = printed.lines().map(masked).collect();
        for want in shown.iter().filter(|l| l.as_str() != "...") {
            assert!(
                printed.contains(&masked(want)),
                "{at}: the README shows\n{want}\nbut it printed\n{}",
                printed.join("\n")
            );
        }
    }
}

#[test]
fn the_readme_links_every_page_of_docs() {
    let readme = std::fs::read_to_string("README.md").unwrap();
    for (file, _) in documents().into_iter().filter(|(f, _)| f != "README.md") {
        assert!(
            readme.contains(&format!("]({file})")),
            "README.md does not link {file}"
        );
    }
    let lines = readme.lines().count();
    assert!(
        lines < 400,
        "README.md has {lines} lines: it is a guide, the reference is docs/"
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

//! `adaptmc columns`: the runs table's columns as a Markdown table (docs/runs-table.md holds it).

use anyhow::Result;

use super::Exit;
use adaptmc::table::runs::COLUMNS;

pub fn run() -> Result<Exit> {
    println!("| column | unit | meaning |\n|---|---|---|");
    for c in COLUMNS {
        // A `|` inside a cell (|e|) would end it.
        let cell = |text: &str| text.replace('|', "\\|");
        println!("| `{}` | {} | {} |", c.name, cell(c.unit), cell(c.doc));
    }
    Ok(Exit::Ok)
}

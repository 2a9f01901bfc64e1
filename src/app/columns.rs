//! `adaptmc columns`: the runs table's columns, as the README documents them.

use anyhow::Result;

use super::EXIT_OK;
use crate::table::runs::COLUMNS;

pub fn run() -> Result<u8> {
    println!("| column | unit | meaning |\n|---|---|---|");
    for c in COLUMNS {
        println!("| `{}` | {} | {} |", c.name, c.unit, c.doc);
    }
    Ok(EXIT_OK)
}

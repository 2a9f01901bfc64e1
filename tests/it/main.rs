//! Integration tests, one binary, modules by topic.

mod cli;
mod laws;
mod support;
mod table1;

//! Integration tests, one binary, modules by topic.

mod campaign;
mod cli;
mod custom_law;
mod gate;
mod kernel;
mod laws;
mod metrics;
mod nights;
mod oracle;
mod pictures;
mod readme;
mod reference;
mod resume;
mod rewrite;
mod robust;
mod sequential;
mod support;
mod table1;
mod verdict;

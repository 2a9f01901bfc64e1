//! Tables adaptmc writes: the runs table and the summary of a campaign as Parquet, and run
//! time histories (traces) as CSV or Parquet.

pub mod read;
pub mod runs;
pub mod summary;
mod trace;

pub use trace::Trace;

/// Errors writing or reading tables.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    /// `op` is what was done: "read", "write" or "create". The I/O error is part of the
    /// message, not a source, so that it is printed once.
    #[error("cannot {op} {path}: {error}")]
    Io {
        op: &'static str,
        path: String,
        error: std::io::Error,
    },
    #[error("Parquet: {0}")]
    Parquet(#[from] parquet::errors::ParquetError),
    #[error("Arrow: {0}")]
    Arrow(#[from] arrow::error::ArrowError),
    #[error("{0}")]
    Invalid(String),
}

//! Reports: `summary.json`, `trajectories.csv`, the design as JSON and as text.

mod atomic;
mod checksum;
mod design_report;
#[cfg(feature = "figures")]
mod figures;
#[cfg(feature = "figures")]
pub mod plots;
mod shards;
mod summary;

pub use atomic::{
    check_replaceable, file_kind, is_temporary_of, short_name, temporary_path, write_atomic,
    write_atomic_bytes, NAME_PREFIX_BYTES,
};
pub use checksum::{checksum_hex, Fnv1a, HashingWriter};
pub use design_report::{design_json, design_text};
#[cfg(feature = "figures")]
pub use figures::{
    figure_frame, fill_runs, fill_statistics, kept_runs, projected_polygon, write_figures, KeptRun,
};
#[cfg(feature = "figures")]
pub use plots::{write_figure_files, FigureData, PlotError};
pub use shards::{
    merge_parts, part_summary, read_part, scenario_fingerprint, study_part, KeptChecksum,
    MergeError, ShardFiles, StudyPart, TrajectoryChecksums, ACCUMULATORS_FILE,
};
pub use summary::{summary_json, summary_table, write_trajectories_csv};

use nalgebra::{DMatrix, DVector};
use serde_json::Value;

/// A matrix as JSON rows.
pub fn matrix_json(m: &DMatrix<f64>) -> Value {
    Value::Array(
        (0..m.nrows())
            .map(|i| Value::from((0..m.ncols()).map(|j| m[(i, j)]).collect::<Vec<f64>>()))
            .collect(),
    )
}

/// A vector as a JSON array.
pub fn vector_json(v: &DVector<f64>) -> Value {
    Value::from(v.iter().copied().collect::<Vec<f64>>())
}

/// A list of vectors as a JSON array of arrays.
pub fn vectors_json(vs: &[DVector<f64>]) -> Value {
    Value::Array(vs.iter().map(vector_json).collect())
}

/// Formats a matrix compactly for the terminal.
pub fn matrix_text(m: &DMatrix<f64>) -> String {
    let rows: Vec<String> = (0..m.nrows())
        .map(|i| {
            (0..m.ncols())
                .map(|j| format!("{:>11.6}", m[(i, j)]))
                .collect::<Vec<_>>()
                .join(" ")
        })
        .collect();
    rows.join("\n")
}

/// Formats a vector compactly.
pub fn vector_text(v: &DVector<f64>) -> String {
    let parts: Vec<String> = v.iter().map(|x| format!("{x:.6}")).collect();
    format!("[{}]", parts.join(", "))
}

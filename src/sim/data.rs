//! Reading measured trajectories for identification: a CSV with a header
//! naming `run`, `step` (or `k`), `x1..xn` and `u1..um`, any other columns ignored — the files
//! of `dsmpc simulate` and the `trajectories.csv` of `dsmpc run` as they are (the latter with
//! one experiment per controller and realization). Bad data is an error naming the line and
//! the column.

use std::collections::BTreeMap;

use nalgebra::DMatrix;
use thiserror::Error;

use super::IdentificationData;

/// Why a data file was refused; `line` is 1-based (the header is line 1).
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum DataError {
    /// The header lacks a column the model needs.
    #[error("line 1: no column `{column}` (the header must name run, step or k, x1..x{n}, u1..u{m}; found: {found})")]
    MissingColumn {
        /// The column.
        column: String,
        /// States of the model.
        n: usize,
        /// Inputs of the model.
        m: usize,
        /// The header's columns.
        found: String,
    },
    /// The header has more state or input columns than the model.
    #[error("line 1: column `{column}` but the model has {expected} {what}; the data do not belong to this model")]
    DimensionMismatch {
        /// The first extra column.
        column: String,
        /// `states` or `inputs`.
        what: &'static str,
        /// The model's count.
        expected: usize,
    },
    /// A column the reader uses is named twice in the header (the second would be ignored).
    #[error("line 1: column `{column}` appears more than once (columns {first} and {second}); name each column once")]
    DuplicateColumn {
        /// The column.
        column: String,
        /// Its first position (1-based).
        first: usize,
        /// Its second position (1-based).
        second: usize,
    },
    /// A value could not be read or is not finite.
    #[error("line {line}, column `{column}`: {reason}")]
    BadValue {
        /// The line.
        line: usize,
        /// The column.
        column: String,
        /// Why.
        reason: String,
    },
    /// Steps of one experiment are not 0, 1, 2, … in order.
    #[error("line {line}: experiment {run} has step {found} after step {previous}; the steps of an experiment must be consecutive and increasing from 0")]
    OutOfOrder {
        /// The line.
        line: usize,
        /// The experiment.
        run: String,
        /// The step before.
        previous: String,
        /// The step found.
        found: usize,
    },
    /// An input is missing where the next step needs it.
    #[error(
        "line {line}: experiment {run} has no input at step {step} but a state at step {next}"
    )]
    MissingInput {
        /// The line.
        line: usize,
        /// The experiment.
        run: String,
        /// The step without an input.
        step: usize,
        /// The step after it.
        next: usize,
    },
    /// Nothing to identify from.
    #[error(
        "the data hold {transitions} transitions (x_k, u_k, x_k+1); at least {needed} are needed"
    )]
    TooFewSamples {
        /// Transitions found.
        transitions: usize,
        /// Transitions needed.
        needed: usize,
    },
    /// The data file cannot be read as a CSV file: missing, not a regular file (a directory, a
    /// device such as /dev/zero, a named pipe that would block), larger than
    /// [`MAX_DATA_BYTES`], or not UTF-8 text.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: String,
        /// Why.
        reason: String,
    },
}

/// The largest identification data file read: 1 GiB (about 15 million transitions of a
/// 2-state model; 500 000 transitions take 2.6 s). A bound like the scenario reader's, so that
/// `/dev/zero` or a runaway file cannot take all memory.
pub const MAX_DATA_BYTES: u64 = 1 << 30;

/// Reads an identification data file as text, bounded and type-checked like a scenario: a
/// regular file of at most [`MAX_DATA_BYTES`] bytes of UTF-8 (checked before opening, so a
/// named pipe is never opened and cannot block; the read stops one byte past the bound if the
/// file grows meanwhile).
pub fn read_data_file(path: &std::path::Path) -> Result<String, DataError> {
    use crate::checks::ReadFailure;
    crate::checks::read_bounded_text(path, MAX_DATA_BYTES).map_err(|f| DataError::File {
        path: crate::display::OneLine(&path.display().to_string()).to_string(),
        reason: match f {
            ReadFailure::Io(e) => e,
            ReadFailure::NotRegular { is_dir } => format!(
                "is {}, not a regular file (the data are a CSV file)",
                if is_dir {
                    "a directory"
                } else {
                    "a device, a pipe or a socket"
                }
            ),
            ReadFailure::TooLarge(Some(len)) => {
                format!("{len} bytes; a data file may have at most {MAX_DATA_BYTES}")
            }
            ReadFailure::TooLarge(None) => {
                format!("more than {MAX_DATA_BYTES} bytes; a data file may have at most that")
            }
            ReadFailure::NotUtf8 { line, byte } => {
                format!("not UTF-8 text (line {line}, byte {byte})")
            }
        },
    })
}

/// One experiment being read: states, inputs (None where empty), the last step.
struct Experiment {
    states: Vec<Vec<f64>>,
    inputs: Vec<Option<Vec<f64>>>,
    lines: Vec<usize>,
}

/// Reads `text` for a model of `n` states and `m` inputs. Experiments are told apart by the
/// `run` column (and `controller`, when there is one); each must list steps 0, 1, 2, … in
/// order, with an input at every step but possibly the last. Experiments with the same `run`
/// value (the controllers of one realization of `dsmpc run`) saw the same w and get the same
/// [`IdentificationData::realization`]. `min_transitions` is the fewest
/// (x_k, u_k, x_{k+1}) triples accepted (the number of parameters to fit).
pub fn read_identification_csv(
    text: &str,
    n: usize,
    m: usize,
    min_transitions: usize,
) -> Result<IdentificationData, DataError> {
    // A UTF-8 byte-order mark, as spreadsheets write one, is not part of the first column's
    // name.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text.lines().enumerate();
    let header: Vec<&str> = lines
        .next()
        .map(|(_, h)| h.split(',').map(str::trim).collect())
        .unwrap_or_default();
    let columns = Columns::of(&header, n, m)?;
    let mut experiments: BTreeMap<(String, String), Experiment> = BTreeMap::new();
    let mut order: Vec<(String, String)> = Vec::new();
    for (i, raw) in lines {
        if raw.trim().is_empty() {
            continue;
        }
        columns.read_line(&header, i + 1, raw, &mut experiments, &mut order)?;
    }
    assemble(&experiments, &order, n, m, min_transitions)
}

/// Where the columns the reader uses are.
struct Columns {
    /// The `run` column.
    run: usize,
    /// The `step` (or `k`) column.
    step: usize,
    /// The `controller` column, if any.
    controller: Option<usize>,
    /// The columns x1..xn.
    xs: Vec<usize>,
    /// The columns u1..um.
    us: Vec<usize>,
}

impl Columns {
    /// The columns of `header` for a model of `n` states and `m` inputs.
    fn of(header: &[&str], n: usize, m: usize) -> Result<Self, DataError> {
        // Every named column once: a second `x1` would be ignored silently. Columns
        // the reader does not use may repeat (they are ignored anyway).
        for (j, h) in header.iter().enumerate() {
            let used = matches!(*h, "run" | "step" | "k" | "controller")
                || h.strip_prefix('x')
                    .or_else(|| h.strip_prefix('u'))
                    .is_some_and(|d| !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit()));
            if let Some(i) = header[..j].iter().position(|g| g == h).filter(|_| used) {
                return Err(DataError::DuplicateColumn {
                    column: (*h).to_string(),
                    first: i + 1,
                    second: j + 1,
                });
            }
        }
        let col = |name: &str| header.iter().position(|h| *h == name);
        let missing = |column: String| DataError::MissingColumn {
            column,
            n,
            m,
            found: header.join(","),
        };
        let run = col("run").ok_or_else(|| missing("run".into()))?;
        let step = col("step")
            .or_else(|| col("k"))
            .ok_or_else(|| missing("step".into()))?;
        let controller = col("controller");
        let xs: Vec<usize> = (1..=n)
            .map(|i| col(&format!("x{i}")).ok_or_else(|| missing(format!("x{i}"))))
            .collect::<Result<_, _>>()?;
        let us: Vec<usize> = (1..=m)
            .map(|i| col(&format!("u{i}")).ok_or_else(|| missing(format!("u{i}"))))
            .collect::<Result<_, _>>()?;
        for (what, prefix, count) in [("states", "x", n), ("inputs", "u", m)] {
            let extra = format!("{prefix}{}", count + 1);
            if col(&extra).is_some() {
                return Err(DataError::DimensionMismatch {
                    column: extra,
                    what,
                    expected: count,
                });
            }
        }
        Ok(Self {
            run,
            step,
            controller,
            xs,
            us,
        })
    }

    /// Reads data line `line` (`raw`) into its experiment, which must be at this step.
    fn read_line(
        &self,
        header: &[&str],
        line: usize,
        raw: &str,
        experiments: &mut BTreeMap<(String, String), Experiment>,
        order: &mut Vec<(String, String)>,
    ) -> Result<(), DataError> {
        let fields: Vec<&str> = raw.split(',').map(str::trim).collect();
        let field = |c: usize| fields.get(c).copied().unwrap_or("");
        let bad = |c: usize, reason: String| DataError::BadValue {
            line,
            column: header[c].to_string(),
            reason,
        };
        if fields.len() < header.len() {
            return Err(DataError::BadValue {
                line,
                column: header[fields.len()].to_string(),
                reason: format!(
                    "the line has {} fields, the header {}",
                    fields.len(),
                    header.len()
                ),
            });
        }
        let number = |c: usize| -> Result<f64, DataError> {
            let v: f64 = field(c)
                .parse()
                .map_err(|_| bad(c, format!("\"{}\" is not a number", field(c))))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(bad(c, format!("{v} is not a finite number")))
            }
        };
        let step: usize = field(self.step).parse().map_err(|_| {
            bad(
                self.step,
                format!("\"{}\" is not a step number", field(self.step)),
            )
        })?;
        let key = (
            self.controller
                .map(|c| field(c).to_string())
                .unwrap_or_default(),
            field(self.run).to_string(),
        );
        let exp = experiments.entry(key.clone()).or_insert_with(|| {
            order.push(key.clone());
            Experiment {
                states: vec![],
                inputs: vec![],
                lines: vec![],
            }
        });
        if step != exp.states.len() {
            return Err(DataError::OutOfOrder {
                line,
                run: key.1,
                previous: exp
                    .states
                    .len()
                    .checked_sub(1)
                    .map_or("none".into(), |p| p.to_string()),
                found: step,
            });
        }
        let x = self
            .xs
            .iter()
            .map(|&c| number(c))
            .collect::<Result<Vec<_>, _>>()?;
        let u = if self.us.iter().all(|&c| field(c).is_empty()) {
            None
        } else {
            Some(
                self.us
                    .iter()
                    .map(|&c| number(c))
                    .collect::<Result<Vec<_>, _>>()?,
            )
        };
        exp.states.push(x);
        exp.inputs.push(u);
        exp.lines.push(line);
        Ok(())
    }
}

/// The experiments, in the order they first appear, as identification data; each needs an
/// input at every step but its last, and together at least `min_transitions` transitions.
fn assemble(
    experiments: &BTreeMap<(String, String), Experiment>,
    order: &[(String, String)],
    n: usize,
    m: usize,
    min_transitions: usize,
) -> Result<IdentificationData, DataError> {
    let mut data = IdentificationData {
        states: vec![],
        inputs: vec![],
        realization: vec![],
    };
    // The realization of each experiment: the index of its `run` value among the distinct
    // values in order of appearance (the controllers of one realization share it).
    let mut realizations: BTreeMap<&str, usize> = BTreeMap::new();
    let mut transitions = 0;
    for key in order {
        let next = realizations.len();
        data.realization
            .push(*realizations.entry(key.1.as_str()).or_insert(next));
        let e = &experiments[key];
        let t = e.states.len() - 1;
        for k in 0..t {
            if e.inputs[k].is_none() {
                return Err(DataError::MissingInput {
                    line: e.lines[k],
                    run: key.1.clone(),
                    step: k,
                    next: k + 1,
                });
            }
        }
        transitions += t;
        data.states
            .push(DMatrix::from_fn(n, t + 1, |i, k| e.states[k][i]));
        data.inputs.push(DMatrix::from_fn(m, t, |i, k| {
            e.inputs[k].as_ref().map_or(0.0, |u| u[i])
        }));
    }
    if transitions < min_transitions.max(1) {
        return Err(DataError::TooFewSamples {
            transitions,
            needed: min_transitions.max(1),
        });
    }
    Ok(data)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::write_identification_csv;

    #[test]
    fn simulate_output_and_trajectories_csv_are_read_back() {
        let data = IdentificationData {
            states: vec![
                DMatrix::from_row_slice(2, 3, &[1.0, 2.0, 3.0, 0.5, 0.25, 0.125]),
                DMatrix::from_row_slice(2, 2, &[-1.0, 1e-300, 7.0, 8.0]),
            ],
            inputs: vec![
                DMatrix::from_row_slice(1, 2, &[0.1, -0.1]),
                DMatrix::from_row_slice(1, 1, &[0.3]),
            ],
            realization: vec![0, 1],
        };
        let mut csv = Vec::new();
        write_identification_csv(&mut csv, &data).unwrap();
        let text = String::from_utf8(csv).unwrap();
        assert_eq!(read_identification_csv(&text, 2, 1, 3).unwrap(), data);
        // trajectories.csv: a controller column and more columns, one experiment per
        // (controller, run).
        let traj = "controller,run,step,x1,x2,u1,y1,setpoint1,fallback\n\
                    a,0,0,1,2,0.5,2,0,0\na,0,1,3,4,,4,0,\nb,0,0,1,2,0.25,2,0,0\nb,0,1,5,6,,6,0,\n";
        let d = read_identification_csv(traj, 2, 1, 1).unwrap();
        assert_eq!(d.states.len(), 2);
        assert_eq!(d.inputs[1][(0, 0)], 0.25);
        // Both controllers saw realization 0: one cluster.
        assert_eq!(d.realization, vec![0, 0]);
        let two = format!("{traj}a,7,0,1,2,0.5,2,0,0\na,7,1,3,4,,4,0,\n");
        let d = read_identification_csv(&two, 2, 1, 1).unwrap();
        assert_eq!(d.realization, vec![0, 0, 1]);
    }

    /// Regression: a spreadsheet's UTF-8 byte-order mark before the header is skipped, and
    /// columns the reader ignores may repeat.
    #[test]
    fn a_byte_order_mark_and_repeated_ignored_columns_are_read() {
        let text = "\u{feff}run,step,x1,x2,u1,note,note\n0,0,1,2,0.5,a,b\n0,1,1.5,2.5,0.4,c,d\n0,2,2,3,,e,f\n";
        let d = read_identification_csv(text, 2, 1, 1).unwrap();
        assert_eq!(d.states.len(), 1);
        assert_eq!(d.states[0][(0, 2)], 2.0);
        assert_eq!(d.inputs[0][(0, 1)], 0.4);
    }

    #[test]
    fn bad_data_names_the_line_and_column() {
        let h = "run,step,x1,x2,u1\n";
        let cases: Vec<(String, &str)> = vec![
            ("run,x1,x2,u1\n0,1,2,3\n".into(), "line 1: no column `step`"),
            ("run,step,x1,u1\n".into(), "line 1: no column `x2`"),
            (
                "run,step,x1,x2,x3,u1\n".into(),
                "line 1: column `x3` but the model has 2 states",
            ),
            (
                format!("{h}0,0,1,nan,0.1\n0,1,1,2,\n"),
                "line 2, column `x2`: NaN is not a finite number",
            ),
            (
                format!("{h}0,0,1,abc,0.1\n"),
                "line 2, column `x2`: \"abc\" is not a number",
            ),
            (
                format!("{h}0,0,1,2,0.1\n0,2,1,2,\n"),
                "line 3: experiment 0 has step 2 after step 0",
            ),
            (
                format!("{h}0,1,1,2,0.1\n"),
                "line 2: experiment 0 has step 1 after step none",
            ),
            (
                format!("{h}0,0,1,2,\n0,1,1,2,\n"),
                "line 2: experiment 0 has no input at step 0",
            ),
            (
                format!("{h}0,0,1,2\n"),
                "line 2, column `u1`: the line has 4 fields",
            ),
            (
                format!("{h}0,0,1,2,0.1\n0,1,1,2,\n"),
                "the data hold 1 transitions",
            ),
            (
                format!("{h}0,-1,1,2,0.1\n"),
                "line 2, column `step`: \"-1\" is not a step number",
            ),
            (String::new(), "line 1: no column `run`"),
            // Regression: the duplicated header of the hostile round.
            (
                "run,step,x1,x2,u1,x1\n0,0,1,2,3,4\n".into(),
                "line 1: column `x1` appears more than once (columns 3 and 6)",
            ),
        ];
        for (text, want) in cases {
            let e = read_identification_csv(&text, 2, 1, 5)
                .unwrap_err()
                .to_string();
            assert!(e.starts_with(want), "{text:?}: {e}");
        }
    }
}

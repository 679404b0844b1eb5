//! Demonstrations and observations as CSV files (documented in `docs/formats.md`).
//!
//! One CSV per demonstration, header `t,<human dofs>,<robot dofs>`, one folder per interaction
//! (`DIR/<interaction>/*.csv`). Observation CSVs are `t,<human dofs>`. `t` is in seconds and
//! strictly increasing; every value is a finite number.

use std::fmt;
use std::path::{Path, PathBuf};

use nalgebra::DMatrix;

/// A data file that could not be used, with the file and (when it applies) the line.
#[derive(Debug, Clone, PartialEq)]
pub struct DataError {
    /// The file (or `<name>` for in-memory input).
    pub file: String,
    /// 1-based line, if the problem is on one line.
    pub line: Option<usize>,
    /// What was wrong.
    pub message: String,
}

impl fmt::Display for DataError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(l) => write!(f, "{}:{}: {}", self.file, l, self.message),
            None => write!(f, "{}: {}", self.file, self.message),
        }
    }
}

impl std::error::Error for DataError {}

fn err(file: &str, line: Option<usize>, message: impl Into<String>) -> DataError {
    DataError { file: file.to_string(), line, message: message.into() }
}

/// A time series read from CSV: `t` and one column per named channel.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// Where it was read from.
    pub source: String,
    /// Column names after `t`.
    pub columns: Vec<String>,
    /// Time stamps (s), strictly increasing.
    pub t: Vec<f64>,
    /// One row per time stamp, one column per channel.
    pub values: DMatrix<f64>,
}

impl Trajectory {
    /// Parses CSV text; `source` names it in errors.
    pub fn parse_csv(text: &str, source: &str) -> Result<Self, DataError> {
        let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
        let (hline, header) = lines.next().ok_or_else(|| err(source, None, "empty file: expected a header `t,<dofs>`"))?;
        let cols: Vec<String> = header.split(',').map(|c| c.trim().to_string()).collect();
        if cols.first().map(String::as_str) != Some("t") {
            return Err(err(source, Some(hline + 1), format!("first column of the header must be `t`, found {:?}", cols[0])));
        }
        let columns: Vec<String> = cols[1..].to_vec();
        for (i, c) in columns.iter().enumerate() {
            if c.is_empty() {
                return Err(err(source, Some(hline + 1), format!("header column {} has no name", i + 2)));
            }
            if columns[..i].contains(c) || c == "t" {
                return Err(err(source, Some(hline + 1), format!("header column {c:?} appears twice")));
            }
        }
        let mut t = Vec::new();
        let mut data = Vec::new();
        for (i, l) in lines {
            let line = i + 1;
            let fields: Vec<&str> = l.split(',').map(str::trim).collect();
            if fields.len() != cols.len() {
                return Err(err(source, Some(line), format!("{} fields, the header has {}", fields.len(), cols.len())));
            }
            for (j, f) in fields.iter().enumerate() {
                let v: f64 = f.parse().map_err(|_| err(source, Some(line), format!("column {:?}: {f:?} is not a number", cols[j])))?;
                if !v.is_finite() {
                    return Err(err(source, Some(line), format!("column {:?}: {f} is not a finite number", cols[j])));
                }
                if j == 0 {
                    if let Some(&prev) = t.last()
                        && v <= prev
                    {
                        return Err(err(source, Some(line), format!("t = {v} does not increase (previous t = {prev})")));
                    }
                    t.push(v);
                } else {
                    data.push(v);
                }
            }
        }
        if t.is_empty() {
            return Err(err(source, None, "no samples after the header"));
        }
        let values = DMatrix::from_row_slice(t.len(), columns.len(), &data);
        Ok(Trajectory { source: source.to_string(), columns, t, values })
    }

    /// Reads a CSV file.
    pub fn read_csv(path: &Path) -> Result<Self, DataError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| err(&name, None, format!("cannot read: {e}")))?;
        Self::parse_csv(&text, &name)
    }

    /// The columns named `names`, in that order (`T × names.len()`); a missing column is an error
    /// naming the file and its header line.
    pub fn select(&self, names: &[String]) -> Result<DMatrix<f64>, DataError> {
        let mut idx = Vec::with_capacity(names.len());
        for n in names {
            match self.columns.iter().position(|c| c == n) {
                Some(i) => idx.push(i),
                None => {
                    return Err(err(&self.source, Some(1), format!("missing column {n:?} (the header has t,{})", self.columns.join(","))));
                }
            }
        }
        Ok(DMatrix::from_fn(self.t.len(), idx.len(), |r, c| self.values[(r, idx[c])]))
    }

    /// Duration `t_last - t_first`.
    pub fn duration(&self) -> f64 {
        self.t.last().unwrap() - self.t[0]
    }

    /// Phases `z = (t - t_0) / duration` in `[0, 1]`.
    pub fn phases(&self) -> Vec<f64> {
        let d = self.duration();
        let t0 = self.t[0];
        self.t.iter().map(|t| if d > 0.0 { (t - t0) / d } else { 0.0 }).collect()
    }
}

/// The demonstrations of one interaction: `DIR/<name>/*.csv`.
#[derive(Debug, Clone)]
pub struct InteractionDemos {
    /// The folder's name, the interaction's name.
    pub name: String,
    /// The folder.
    pub dir: PathBuf,
    /// One trajectory per CSV, in file-name order.
    pub demos: Vec<Trajectory>,
}

/// Reads `DIR/<interaction>/*.csv` for every sub-folder of `dir`, in name order.
pub fn read_demo_dir(dir: &Path) -> Result<Vec<InteractionDemos>, DataError> {
    let dname = dir.display().to_string();
    let rd = std::fs::read_dir(dir).map_err(|e| err(&dname, None, format!("cannot read the demonstrations folder: {e}")))?;
    let mut subdirs: Vec<PathBuf> = rd.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.is_dir()).collect();
    subdirs.sort();
    if subdirs.is_empty() {
        return Err(err(&dname, None, "no interaction folders: expected DIR/<interaction>/*.csv"));
    }
    let mut out = Vec::new();
    for sd in subdirs {
        let sname = sd.display().to_string();
        let mut files: Vec<PathBuf> = std::fs::read_dir(&sd)
            .map_err(|e| err(&sname, None, format!("cannot read: {e}")))?
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "csv"))
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(err(&sname, None, "no .csv demonstrations in this interaction folder"));
        }
        let demos = files.iter().map(|f| Trajectory::read_csv(f)).collect::<Result<Vec<_>, _>>()?;
        let name = sd.file_name().unwrap().to_string_lossy().to_string();
        out.push(InteractionDemos { name, dir: sd, demos });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_a_demonstration() {
        let t = Trajectory::parse_csv("t,hx,hy,q1\n0,1,2,3\n0.5, 1.5 ,2.5,3.5\n\n1.0,2,3,4\n", "d.csv").unwrap();
        assert_eq!(t.columns, vec!["hx", "hy", "q1"]);
        assert_eq!(t.t, vec![0.0, 0.5, 1.0]);
        assert_eq!(t.values[(1, 1)], 2.5);
        assert_eq!(t.phases(), vec![0.0, 0.5, 1.0]);
        let sel = t.select(&["q1".into(), "hx".into()]).unwrap();
        assert_eq!(sel[(2, 0)], 4.0);
        assert_eq!(sel[(2, 1)], 2.0);
    }

    #[test]
    fn errors_name_the_file_and_line() {
        let e = Trajectory::parse_csv("t,a\n0,1\n1,NaN\n", "x.csv").unwrap_err();
        assert_eq!(e.to_string(), "x.csv:3: column \"a\": NaN is not a finite number");
        let e = Trajectory::parse_csv("t,a\n0,1\n0,2\n", "x.csv").unwrap_err();
        assert_eq!(e.to_string(), "x.csv:3: t = 0 does not increase (previous t = 0)");
        let e = Trajectory::parse_csv("t,a\n0,1\n1\n", "x.csv").unwrap_err();
        assert_eq!(e.to_string(), "x.csv:3: 1 fields, the header has 2");
        let e = Trajectory::parse_csv("time,a\n0,1\n", "x.csv").unwrap_err();
        assert!(e.to_string().starts_with("x.csv:1: first column"));
        let e = Trajectory::parse_csv("t,a\n0,abc\n", "x.csv").unwrap_err();
        assert_eq!(e.to_string(), "x.csv:2: column \"a\": \"abc\" is not a number");
        let t = Trajectory::parse_csv("t,a\n0,1\n", "x.csv").unwrap();
        let e = t.select(&["b".into()]).unwrap_err();
        assert_eq!(e.to_string(), "x.csv:1: missing column \"b\" (the header has t,a)");
        assert!(Trajectory::parse_csv("", "x.csv").unwrap_err().to_string().contains("empty"));
        assert!(Trajectory::parse_csv("t,a\n", "x.csv").unwrap_err().to_string().contains("no samples"));
    }

    #[test]
    fn reads_a_demo_folder() {
        let d = tempfile::tempdir().unwrap();
        std::fs::create_dir(d.path().join("plate")).unwrap();
        std::fs::create_dir(d.path().join("screw")).unwrap();
        std::fs::write(d.path().join("plate/a.csv"), "t,x\n0,0\n1,1\n").unwrap();
        std::fs::write(d.path().join("plate/b.csv"), "t,x\n0,0\n2,1\n").unwrap();
        std::fs::write(d.path().join("screw/a.csv"), "t,x\n0,1\n1,0\n").unwrap();
        std::fs::write(d.path().join("screw/notes.txt"), "ignored").unwrap();
        let all = read_demo_dir(d.path()).unwrap();
        assert_eq!(all.len(), 2);
        assert_eq!(all[0].name, "plate");
        assert_eq!(all[0].demos.len(), 2);
        assert_eq!(all[1].demos.len(), 1);
        std::fs::write(d.path().join("screw/bad.csv"), "t,x\n0,1\n1,inf\n").unwrap();
        let e = read_demo_dir(d.path()).unwrap_err();
        assert!(e.to_string().ends_with("bad.csv:3: column \"x\": inf is not a finite number"), "{e}");
    }
}

//! The Interaction ProMP model file (`aip-ipromp`, version 2; version 1 is still read), documented
//! in `docs/formats.md`. Everything needed to recompute every prediction is in the file.

use std::path::Path;

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::basis::GaussianBasis;
use crate::ipromp::{Calibration, Duration, InteractionPrimitive};

/// The `format` string of a model file.
pub const FORMAT: &str = "aip-ipromp";
/// The version this writer writes.
pub const VERSION: u32 = 2;
/// The versions this reader reads: 1 (no shrinkage, no calibration record, duration mean and
/// std only) and 2.
pub const READS: [u32; 2] = [1, 2];

/// A set of Interaction ProMPs sharing the same human DoFs.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// The primitives, one per interaction pattern.
    pub interactions: Vec<InteractionPrimitive>,
}

/// A model file that could not be used; names the file and the key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}: {key}: {message}")]
pub struct ModelError {
    /// The file.
    pub file: String,
    /// The JSON key path (e.g. `interactions[1].cov`), or `(file)`.
    pub key: String,
    /// What is wrong.
    pub message: String,
}

#[derive(Serialize, Deserialize)]
struct FileHeader {
    format: Option<String>,
    version: Option<serde_json::Value>,
}

#[derive(Serialize, Deserialize)]
struct FileModel {
    format: String,
    version: u32,
    interactions: Vec<FileInteraction>,
}

#[derive(Serialize, Deserialize)]
struct FileBasis {
    kind: String,
    centers: Vec<f64>,
    width: f64,
    normalized: bool,
}

#[derive(Serialize, Deserialize)]
struct FileInteraction {
    name: String,
    human_dofs: Vec<String>,
    robot_dofs: Vec<String>,
    basis: FileBasis,
    ridge: f64,
    mean: Vec<f64>,
    cov: Vec<Vec<f64>>,
    obs_noise: f64,
    duration: FileDuration,
    #[serde(default)]
    demonstrations: usize,
    /// Version 2.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    shrinkage: Option<f64>,
    /// Version 2.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    calibration: Option<Calibration>,
}

#[derive(Serialize, Deserialize)]
struct FileDuration {
    mean: f64,
    std: f64,
    /// Version 2.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    min: Option<f64>,
    /// Version 2.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    max: Option<f64>,
}

impl Model {
    /// Builds a model, checking that all primitives observe the same human DoFs and have
    /// distinct names.
    pub fn new(interactions: Vec<InteractionPrimitive>) -> Result<Self, String> {
        if interactions.is_empty() {
            return Err("a model needs at least one interaction".into());
        }
        for (i, p) in interactions.iter().enumerate() {
            if p.human_dofs != interactions[0].human_dofs {
                return Err(format!(
                    "interaction {:?} observes human DoFs {:?}, interaction {:?} observes {:?}: all must be the same",
                    p.name, p.human_dofs, interactions[0].name, interactions[0].human_dofs
                ));
            }
            if interactions[..i].iter().any(|q| q.name == p.name) {
                return Err(format!("interaction name {:?} appears twice", p.name));
            }
        }
        Ok(Model { interactions })
    }

    /// Trains one primitive per interaction folder (eq. 2 and 3), in folder order.
    pub fn train(
        sets: &[crate::demos::InteractionDemos],
        human: &[String],
        robot: &[String],
        opts: &crate::ipromp::TrainOptions,
    ) -> Result<Self, String> {
        let prims = sets
            .iter()
            .map(|s| {
                InteractionPrimitive::train(&s.name, human, robot, &s.demos, opts)
                    .map_err(|e| format!("interaction {:?} ({}): {e}", s.name, s.dir.display()))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Model::new(prims)
    }

    /// The human DoFs every primitive observes.
    pub fn human_dofs(&self) -> &[String] {
        &self.interactions[0].human_dofs
    }

    /// The primitive called `name`.
    pub fn get(&self, name: &str) -> Option<&InteractionPrimitive> {
        self.interactions.iter().find(|p| p.name == name)
    }

    /// The model as JSON text.
    pub fn to_json(&self) -> String {
        let fm = FileModel {
            format: FORMAT.into(),
            version: VERSION,
            interactions: self
                .interactions
                .iter()
                .map(|p| FileInteraction {
                    name: p.name.clone(),
                    human_dofs: p.human_dofs.clone(),
                    robot_dofs: p.robot_dofs.clone(),
                    basis: FileBasis {
                        kind: "gaussian".into(),
                        centers: p.basis.centers.clone(),
                        width: p.basis.width,
                        normalized: p.basis.normalized,
                    },
                    ridge: p.ridge,
                    mean: p.mean.iter().copied().collect(),
                    cov: (0..p.cov.nrows()).map(|r| p.cov.row(r).iter().copied().collect()).collect(),
                    obs_noise: p.obs_noise,
                    duration: FileDuration {
                        mean: p.duration.mean,
                        std: p.duration.std,
                        min: Some(p.duration.min),
                        max: Some(p.duration.max),
                    },
                    demonstrations: p.demonstrations,
                    shrinkage: Some(p.shrinkage),
                    calibration: Some(p.calibration.clone()),
                })
                .collect(),
        };
        serde_json::to_string(&fm).expect("a model always serialises")
    }

    /// Writes the model file.
    pub fn save(&self, path: &Path) -> std::io::Result<()> {
        std::fs::write(path, self.to_json())
    }

    /// Reads a model file.
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ModelError {
            file: name.clone(),
            key: "(file)".into(),
            message: format!("cannot read: {e}"),
        })?;
        Self::from_json(&text, &name)
    }

    /// Parses model JSON; `file` names it in errors. Rejects another format or an unknown version.
    pub fn from_json(text: &str, file: &str) -> Result<Self, ModelError> {
        let e = |key: &str, message: String| ModelError { file: file.to_string(), key: key.to_string(), message };
        let header: FileHeader = serde_json::from_str(text).map_err(|err| e("(file)", format!("not valid JSON: {err}")))?;
        match header.format.as_deref() {
            Some(FORMAT) => {}
            Some(other) => return Err(e("format", format!("is {other:?}, expected {FORMAT:?}"))),
            None => return Err(e("format", format!("missing; expected {FORMAT:?}"))),
        }
        let version = match header.version {
            Some(serde_json::Value::Number(n)) if n.as_u64().is_some_and(|v| READS.contains(&(v as u32))) => n.as_u64().unwrap_or(0) as u32,
            Some(v) => return Err(e("version", format!("{v} is not supported; this reader knows versions {READS:?}"))),
            None => return Err(e("version", "missing".into())),
        };
        let fm: FileModel =
            serde_json::from_str(text).map_err(|err| e("(file)", format!("does not match format {FORMAT} v{version}: {err}")))?;
        let mut out = Vec::new();
        for (i, fi) in fm.interactions.into_iter().enumerate() {
            let key = |k: &str| format!("interactions[{i}].{k}");
            if fi.basis.kind != "gaussian" {
                return Err(e(&key("basis.kind"), format!("{:?} is not supported; only \"gaussian\"", fi.basis.kind)));
            }
            let n = fi.mean.len();
            if fi.cov.len() != n {
                return Err(e(&key("cov"), format!("has {} rows, the mean has {n} entries", fi.cov.len())));
            }
            if let Some((r, row)) = fi.cov.iter().enumerate().find(|(_, row)| row.len() != n) {
                return Err(e(&format!("interactions[{i}].cov[{r}]"), format!("has {} entries, expected {n}", row.len())));
            }
            let cov = DMatrix::from_fn(n, n, |r, c| fi.cov[r][c]);
            let basis = GaussianBasis { centers: fi.basis.centers, width: fi.basis.width, normalized: fi.basis.normalized };
            let d = &fi.duration;
            let (min, max) = match (version, d.min, d.max) {
                (2, Some(lo), Some(hi)) => (lo, hi),
                (2, _, _) => {
                    return Err(e(&key("duration"), "version 2 needs min and max (the shortest and longest demonstration)".into()));
                }
                // version 1 kept mean and std: the range two deviations either side
                _ => ((d.mean - 2.0 * d.std).max(0.5 * d.mean), d.mean + 2.0 * d.std),
            };
            let duration = Duration { mean: d.mean, std: d.std, min, max };
            let (shrinkage, calibration) = match (version, fi.shrinkage, fi.calibration) {
                (2, Some(s), Some(c)) if (0.0..=1.0).contains(&s) => (s, c),
                (2, Some(s), Some(_)) => return Err(e(&key("shrinkage"), format!("{s} must be in [0, 1]"))),
                (2, _, _) => return Err(e(&key("calibration"), "version 2 needs shrinkage and calibration".into())),
                _ => {
                    (0.0, Calibration { method: "residual".into(), folds: 0, held_out_log_likelihood: None, residual_noise: fi.obs_noise })
                }
            };
            let p = InteractionPrimitive::new(
                fi.name,
                fi.human_dofs,
                fi.robot_dofs,
                basis,
                fi.ridge,
                DVector::from_vec(fi.mean),
                cov,
                fi.obs_noise,
                duration,
                fi.demonstrations,
            )
            .map_err(|err| e(&format!("interactions[{i}]"), err.to_string()))?
            .with_calibration(shrinkage, calibration);
            out.push(p);
        }
        Model::new(out).map_err(|m| e("interactions", m))
    }
}

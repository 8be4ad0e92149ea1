//! The recorded planning cycles (`benches/fixtures/planning/*.npz`, written by
//! `benches/record_planning.py`): the exact inputs the planner handed to the core in real
//! closed-loop cycles (IR-Pred's multi-modal predictions on highway-env intersection scenes,
//! lattice candidates along the ego's route). `cycle_*` are the cycles with the most agents in reach,
//! `select_*` those whose planner call (`select`) had to score the most candidates: the tail of the
//! closed loop's score latency.
//!
//! Entry points: [`planning_fixtures`] (every file, sorted by name) and [`Fixture::load`]; a
//! [`Fixture`] borrows as a [`Scene`] with [`Fixture::scene`] and carries its [`RiskConfig`].

use std::fs::File;
use std::path::{Path, PathBuf};

use ndarray::{Array0, Array1, Array2, Array3, Array4, Array5, s};
use ndarray_npy::NpzReader;
use riskcore::config::FieldValue;
use riskcore::{AgentType, EgoParams, RiskConfig, Scene};

/// The folder of the planning fixtures (`<repo>/benches/fixtures/planning`).
pub fn planning_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../benches/fixtures/planning")
}

/// One recorded cycle, owned.
#[derive(Debug, Clone)]
pub struct Fixture {
    /// The file's stem (`cycle_00`, ...).
    pub name: String,
    /// (C, T, 4).
    pub ego_states: Array3<f64>,
    /// (N, M, T, 2).
    pub agent_means: Array4<f64>,
    /// (N, M, T, 2, 2).
    pub agent_covs: Array5<f64>,
    /// (N, M, T).
    pub agent_yaws: Array3<f64>,
    /// (N, M).
    pub mode_probs: Array2<f64>,
    /// (N, 2).
    pub agent_sizes: Array2<f64>,
    /// (N,).
    pub agent_types: Vec<AgentType>,
    /// Road-boundary polylines.
    pub road_boundary: Vec<Array2<f64>>,
    /// (P, 2).
    pub reference_path: Array2<f64>,
    /// Step length of the scored steps (s).
    pub dt: f64,
    /// Ego (length, width).
    pub ego_size: [f64; 2],
    /// The planner's risk configuration.
    pub config: RiskConfig,
}

/// An error reading a fixture, with the file named.
#[derive(Debug)]
pub struct FixtureError(pub String);

impl std::fmt::Display for FixtureError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for FixtureError {}

impl Fixture {
    /// Read one `.npz` file.
    ///
    /// # Errors
    /// A [`FixtureError`] naming the file and the array that could not be read.
    pub fn load(path: &Path) -> Result<Fixture, FixtureError> {
        let err = |what: &str, e: &dyn std::fmt::Display| {
            FixtureError(format!("{}: {what}: {e}", path.display()))
        };
        let file = File::open(path).map_err(|e| err("open", &e))?;
        let mut z = NpzReader::new(file).map_err(|e| err("npz", &e))?;
        macro_rules! get {
            ($name:literal, $ty:ty) => {{
                let a: $ty = z
                    .by_name(concat!($name, ".npy"))
                    .map_err(|e| err($name, &e))?;
                a
            }};
        }
        let ego_states = get!("ego_states", Array3<f64>);
        let agent_means = get!("agent_means", Array4<f64>);
        let agent_covs = get!("agent_covs", Array5<f64>);
        let agent_yaws = get!("agent_yaws", Array3<f64>);
        let mode_probs = get!("mode_probs", Array2<f64>);
        let agent_sizes = get!("agent_sizes", Array2<f64>);
        let codes = get!("agent_types", Array1<i64>);
        let boundary_xy = get!("boundary_xy", Array2<f64>);
        let offsets = get!("boundary_offsets", Array1<i64>);
        let reference_path = get!("reference_path", Array2<f64>);
        let dt = get!("dt", Array0<f64>).into_scalar();
        let ego_size = get!("ego_size", Array1<f64>);
        // The config: the UTF-8 bytes of the JSON object of the RiskConfig's fields.
        let bytes = get!("config_json", Array1<u8>);
        let json = String::from_utf8(bytes.to_vec()).map_err(|e| err("config_json", &e))?;
        let config = config_from_json(&json).map_err(|e| err("config_json", &e))?;
        let agent_types = codes
            .iter()
            .map(|&c| {
                AgentType::ALL
                    .get(c as usize)
                    .copied()
                    .ok_or_else(|| err("agent_types", &format!("unknown code {c}")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let road_boundary = offsets
            .windows(2)
            .into_iter()
            .map(|w| {
                boundary_xy
                    .slice(s![w[0] as usize..w[1] as usize, ..])
                    .to_owned()
            })
            .collect();
        Ok(Fixture {
            name: path
                .file_stem()
                .map_or_else(String::new, |s| s.to_string_lossy().into_owned()),
            ego_states,
            agent_means,
            agent_covs,
            agent_yaws,
            mode_probs,
            agent_sizes,
            agent_types,
            road_boundary,
            reference_path,
            dt,
            ego_size: [ego_size[0], ego_size[1]],
            config,
        })
    }

    /// Borrow as a scene.
    pub fn scene(&self) -> Scene<'_> {
        Scene {
            ego_states: self.ego_states.view(),
            ego: EgoParams {
                length: self.ego_size[0],
                width: self.ego_size[1],
                ..EgoParams::default()
            },
            agent_means: self.agent_means.view(),
            agent_covs: self.agent_covs.view(),
            agent_sizes: self.agent_sizes.view(),
            agent_types: self.agent_types.clone(),
            agent_yaws: Some(self.agent_yaws.view()),
            agent_speeds: None,
            mode_probs: Some(self.mode_probs.view()),
            agent_masses: None,
            dt: self.dt,
            road_boundary: self.road_boundary.iter().map(|b| b.view()).collect(),
            reference_path: Some(self.reference_path.view()),
        }
    }

    /// C N M T.
    pub fn evaluations(&self) -> usize {
        let s = self.agent_means.shape();
        self.ego_states.shape()[0] * s[0] * s[1] * s[2]
    }
}

/// Every planning fixture, sorted by file name.
///
/// # Errors
/// The first file that cannot be read, or a missing folder.
pub fn planning_fixtures() -> Result<Vec<Fixture>, FixtureError> {
    let dir = planning_dir();
    let mut paths: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map_err(|e| FixtureError(format!("{}: {e}", dir.display())))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "npz"))
        .collect();
    paths.sort();
    paths.iter().map(|p| Fixture::load(p)).collect()
}

/// A [`RiskConfig`] from the JSON object of its fields (missing fields keep their defaults).
pub fn config_from_json(text: &str) -> Result<RiskConfig, String> {
    let value: serde_json::Value = serde_json::from_str(text).map_err(|e| e.to_string())?;
    let obj = value.as_object().ok_or("not a JSON object")?;
    let mut config = RiskConfig::default();
    for (k, v) in obj {
        let fv = match v {
            serde_json::Value::Null => FieldValue::Null,
            serde_json::Value::Bool(b) => FieldValue::Bool(*b),
            serde_json::Value::Number(n) => FieldValue::Number(n.as_f64().ok_or("bad number")?),
            serde_json::Value::String(s) => FieldValue::Name(s),
            other => return Err(format!("{k}: unsupported value {other}")),
        };
        config.set_field(k, fv).map_err(|e| e.to_string())?;
    }
    config.validate().map_err(|e| e.to_string())?;
    Ok(config)
}

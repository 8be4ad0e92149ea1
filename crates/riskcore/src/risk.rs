//! Risk per (candidate, agent) (spec section 4): R_ego,j = max_t H_ego P and R_obs,j = max_t H_obs P
//! per mode, then the mode expectation (`expected`) or the most probable mode (`top`).
//!
//! Entry points:
//! - [`AgentTable::new`]: everything about the agents that does not depend on the candidate, built once
//!   per call (per (j, m, t) [`AgentStep`]s, masses, protection, mode weights, culling boxes).
//! - [`ego_steps`]: one candidate's [`EgoStep`]s (speed derived by [`crate::kinematics`] when absent).
//! - [`candidate_risk`]: the per-agent [`AgentRisk`] of one candidate.
//!
//! Conventions (the Python twin follows them):
//! - A step whose P is below `gate_probability` contributes nothing (its harm is not evaluated), so
//!   the results do not depend on which steps the gate skipped.
//! - `max_harm` (and the ego's `max_ego_harm`) is the maximum harm over the counted modes and the
//!   steps with P >= `gate_probability`; 0 when there are none.
//! - Counted modes: those with p_m > 0 (`expected`) or only the most probable one (`top`, lowest
//!   index on ties). `max_prob` is over the counted modes too.
//! - `max_risk_step` is, in the most probable mode, the step maximising max(H_ego P, H_obs P)
//!   (first on ties), -1 when no step has P >= `gate_probability`.

use crate::agent::AgentType;
#[cfg(target_arch = "x86_64")]
use crate::bvn::tetrachoric_batch_avx512;
use crate::bvn::{SERIES_LANES, SeriesElement};
use crate::config::{ModeAggregation, ProbabilityMode, RiskConfig};
use crate::error::{RiskError, try_vec_with_capacity};
use crate::harm::{HarmModel, Party, crash_harm_with_headings};
use crate::input::{Dims, Scene};
#[cfg(target_arch = "x86_64")]
use crate::isa::Avx2Lanes;
use crate::isa::{Isa, Lanes, Portable, WIDE_MIN_EXACT};
use crate::kinematics::{derive_speed_unchecked, derive_yaw_speed_unchecked};
use crate::probability::{
    AgentStep, EgoStep, Footprint, Gate, PointBound, Prepared, combine_points, probability,
    tail_bound_from,
};

/// Steps per block of the branch and bound's block cull: an ego candidate whose centres over a block
/// lie outside the agent's inflated box there is coarse-gated at each of those steps, so the block
/// is skipped with one box test instead of one gate test per step.
pub const BLOCK_STEPS: usize = 5;

/// What the agent table's (N, M, T) entries are called in a `MemoryError`.
pub(crate) const AGENT_TABLE_STEPS: &str = "the agent table's per-(agent, mode, step) entries";

/// Per-agent constants.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentInfo {
    /// Mass in kg (override or type rule on the true size).
    pub mass: f64,
    /// Protected road user.
    pub protected: bool,
    /// Length and width used for the validity-level-1 boxes (margin-inflated in `etp` mode).
    pub box_size: [f64; 2],
    /// Mode weights p_m (uniform when not given).
    pub mode_weights: Vec<f64>,
    /// The most probable mode (lowest index on ties).
    pub top_mode: usize,
    /// World AABB [min x, min y, max x, max y] of every agent centre over all modes and steps,
    /// inflated by the largest coarse gate radius: an ego centre outside it is gated at every step.
    pub reach: [f64; 4],
}

/// Everything about the agents that does not depend on the candidate.
#[derive(Debug, Clone)]
pub struct AgentTable {
    /// N.
    pub n_agents: usize,
    /// M.
    pub n_modes: usize,
    /// T.
    pub n_steps: usize,
    /// (N, M, T) row-major.
    pub steps: Vec<AgentStep>,
    /// (N,).
    pub agents: Vec<AgentInfo>,
    /// (N, M, blocks) row-major: per block of [`BLOCK_STEPS`] steps of each (j, m) track, the world
    /// box [min x, min y, max x, max y] of the agent centres inflated by the block's largest coarse
    /// gate radius (see [`AgentTable::block_reach`]).
    pub block_reach: Vec<[f64; 4]>,
    /// Blocks per track: ceil(T / [`BLOCK_STEPS`]).
    pub n_blocks: usize,
    /// The ego footprint.
    pub footprint: Footprint,
    /// The gate of this call.
    pub gate: Gate,
    /// Ego mass (kg).
    pub ego_mass: f64,
    /// Whether the ego is a protected road user.
    pub ego_protected: bool,
    /// The harm model.
    pub harm_model: HarmModel,
    /// The least harm of either party ([`RiskConfig::harm_floor`]).
    pub harm_floor: f64,
}

impl AgentTable {
    /// Build the table of a validated scene (panics where [`AgentTable::try_new`] returns an error).
    pub fn new(scene: &Scene<'_>, dims: &Dims, config: &RiskConfig) -> Self {
        Self::try_new(scene, dims, config, "agent table").unwrap_or_else(|e| panic!("{e}"))
    }

    /// Build the table of a validated scene, or [`RiskError::Memory`] (naming `arg`, the call) when
    /// its per-(agent, mode, step) entries cannot be allocated. Until session 38 they were allocated
    /// infallibly: 6 million (agent, mode, step) entries (96 MB of means, the covariances broadcast)
    /// need 1.6 GB here, and under a memory limit the failed allocation aborted the Python process.
    pub fn try_new(
        scene: &Scene<'_>,
        dims: &Dims,
        config: &RiskConfig,
        arg: &'static str,
    ) -> Result<Self, RiskError> {
        let (n, m, t) = (dims.n_agents, dims.n_modes, dims.n_steps);
        let footprint = Footprint::new(scene.ego.length, scene.ego.width, config.probability_mode);
        let gate = Gate::new(config);
        let etp = config.probability_mode == ProbabilityMode::Etp;
        let (len_margin, wid_margin) = if etp {
            (config.etp_length_margin_m, config.etp_width_margin_m)
        } else {
            (0.0, 0.0)
        };
        let etp_gate = etp.then_some(config.etp_gate_m);
        let n_blocks = t.div_ceil(BLOCK_STEPS);
        let (mut steps, _) = try_vec_with_capacity(arg, AGENT_TABLE_STEPS, &[n, m, t])?;
        let (mut block_reach, _) = try_vec_with_capacity(
            arg,
            "the agent table's per-(agent, mode, step block) gate reaches",
            &[n, m, n_blocks],
        )?;
        let mut agents = Vec::with_capacity(n);
        let mut xs = vec![0.0; t];
        let mut ys = vec![0.0; t];
        for j in 0..n {
            let (length, width) = (scene.agent_sizes[[j, 0]], scene.agent_sizes[[j, 1]]);
            let ty: AgentType = scene.agent_types[j];
            let mass = scene
                .agent_masses
                .as_ref()
                .map_or_else(|| ty.mass(length, width), |ms| ms[j]);
            let mode_weights: Vec<f64> = match &scene.mode_probs {
                Some(p) => (0..m).map(|k| p[[j, k]]).collect(),
                None => vec![1.0 / m as f64; m],
            };
            let top_mode = (0..m).fold(0, |best, k| {
                if mode_weights[k] > mode_weights[best] {
                    k
                } else {
                    best
                }
            });
            let mut reach = [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ];
            for k in 0..m {
                for s in 0..t {
                    xs[s] = scene.agent_means[[j, k, s, 0]];
                    ys[s] = scene.agent_means[[j, k, s, 1]];
                }
                let derived = match (&scene.agent_yaws, &scene.agent_speeds) {
                    (Some(_), Some(_)) => None,
                    _ => Some(derive_yaw_speed_unchecked(
                        &xs,
                        &ys,
                        scene.dt,
                        config.stationary_threshold_m,
                    )),
                };
                for s in 0..t {
                    let yaw = scene.agent_yaws.as_ref().map_or_else(
                        || derived.as_ref().map_or(0.0, |d| d.0[s]),
                        |a| a[[j, k, s]],
                    );
                    let speed = scene.agent_speeds.as_ref().map_or_else(
                        || derived.as_ref().map_or(0.0, |d| d.1[s]),
                        |a| a[[j, k, s]],
                    );
                    let cv = [
                        [
                            scene.agent_covs[[j, k, s, 0, 0]],
                            scene.agent_covs[[j, k, s, 0, 1]],
                        ],
                        [
                            scene.agent_covs[[j, k, s, 1, 0]],
                            scene.agent_covs[[j, k, s, 1, 1]],
                        ],
                    ];
                    let step = AgentStep::new(
                        [xs[s], ys[s]],
                        yaw,
                        speed,
                        cv,
                        length + len_margin,
                        config.zero_cov_fallback,
                        &footprint,
                        &gate,
                        etp_gate,
                    );
                    let r = step.gate_radius2.sqrt();
                    reach[0] = reach[0].min(xs[s] - r);
                    reach[1] = reach[1].min(ys[s] - r);
                    reach[2] = reach[2].max(xs[s] + r);
                    reach[3] = reach[3].max(ys[s] + r);
                    steps.push(step);
                }
                let track = &steps[steps.len() - t..];
                block_reach.extend(track.chunks(BLOCK_STEPS).map(Self::block_box));
            }
            agents.push(AgentInfo {
                mass,
                protected: ty.is_protected(),
                box_size: [length + len_margin, width + wid_margin],
                mode_weights,
                top_mode,
                reach,
            });
        }
        let ego_mass = scene
            .ego
            .mass
            .unwrap_or_else(|| scene.ego.agent_type.mass(scene.ego.length, scene.ego.width));
        Ok(AgentTable {
            n_agents: n,
            n_modes: m,
            n_steps: t,
            steps,
            agents,
            block_reach,
            n_blocks,
            footprint,
            gate,
            ego_mass,
            ego_protected: scene.ego.agent_type.is_protected(),
            harm_model: config.harm_model,
            harm_floor: config.harm_floor,
        })
    }

    /// The box of one block of a track: the centres' bounding box grown by the largest coarse gate
    /// radius, itself raised by 1e-12 relative and absolute so that "the ego box is disjoint from it"
    /// implies the gate's own `d² > r²` test at every step of the block despite rounding.
    fn block_box(block: &[AgentStep]) -> [f64; 4] {
        let mut b = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        let mut r2: f64 = 0.0;
        for a in block {
            b = [
                b[0].min(a.mean[0]),
                b[1].min(a.mean[1]),
                b[2].max(a.mean[0]),
                b[3].max(a.mean[1]),
            ];
            r2 = r2.max(a.gate_radius2);
        }
        let r = r2.sqrt() * (1.0 + 1e-12) + 1e-12;
        [b[0] - r, b[1] - r, b[2] + r, b[3] + r]
    }

    /// The block boxes of the (j, m) track.
    ///
    /// # Panics
    /// If `j >= n_agents` or `m >= n_modes` (plain indexing, as a slice's).
    #[inline]
    pub fn block_reach(&self, j: usize, m: usize) -> &[[f64; 4]] {
        let start = (j * self.n_modes + m) * self.n_blocks;
        &self.block_reach[start..start + self.n_blocks]
    }

    /// The step (j, m, t).
    ///
    /// # Panics
    /// If an index is out of range (`j >= n_agents`, `m >= n_modes`, `t >= n_steps`).
    #[inline]
    pub fn step(&self, j: usize, m: usize, t: usize) -> &AgentStep {
        &self.steps[(j * self.n_modes + m) * self.n_steps + t]
    }

    /// The (j, m) track.
    ///
    /// # Panics
    /// If `j >= n_agents` or `m >= n_modes`.
    #[inline]
    pub fn track(&self, j: usize, m: usize) -> &[AgentStep] {
        let start = (j * self.n_modes + m) * self.n_steps;
        &self.steps[start..start + self.n_steps]
    }

    /// Whether a candidate whose ego centres lie in `bbox` = [min x, min y, max x, max y] is gated
    /// against agent j at every step.
    #[inline]
    pub fn out_of_reach(&self, j: usize, bbox: &[f64; 4]) -> bool {
        let r = &self.agents[j].reach;
        bbox[2] < r[0] || bbox[0] > r[2] || bbox[3] < r[1] || bbox[1] > r[3]
    }

    /// Whether mode m of agent j counts under `modes`.
    #[inline]
    pub fn counts(&self, j: usize, m: usize, modes: ModeAggregation) -> bool {
        match modes {
            ModeAggregation::Expected => self.agents[j].mode_weights[m] > 0.0,
            ModeAggregation::Top => self.agents[j].top_mode == m,
        }
    }
}

/// One candidate's ego states as [`EgoStep`]s.
///
/// # Panics
/// If `c >= dims.n_candidates` or `dims` is not the scene's (from [`Scene::validate`]).
pub fn ego_steps(scene: &Scene<'_>, dims: &Dims, c: usize) -> Vec<EgoStep> {
    let t = dims.n_steps;
    let e = &scene.ego_states;
    if dims.ego_has_speed {
        (0..t)
            .map(|s| EgoStep::new(e[[c, s, 0]], e[[c, s, 1]], e[[c, s, 2]], e[[c, s, 3]]))
            .collect()
    } else {
        let v = derived_ego_speeds(scene, dims, c);
        (0..t)
            .map(|s| EgoStep::new(e[[c, s, 0]], e[[c, s, 1]], e[[c, s, 2]], v[s]))
            .collect()
    }
}

/// Candidate c's speeds implied by its positions (a scene without a speed column): the speeds its
/// [`ego_steps`] carry then.
///
/// # Panics
/// As [`ego_steps`].
pub fn derived_ego_speeds(scene: &Scene<'_>, dims: &Dims, c: usize) -> Vec<f64> {
    let e = &scene.ego_states;
    let xs: Vec<f64> = (0..dims.n_steps).map(|s| e[[c, s, 0]]).collect();
    let ys: Vec<f64> = (0..dims.n_steps).map(|s| e[[c, s, 1]]).collect();
    derive_speed_unchecked(&xs, &ys, scene.dt)
}

/// The bounding box [min x, min y, max x, max y] of the ego centres.
pub fn ego_bbox(ego: &[EgoStep]) -> [f64; 4] {
    ego.iter().fold(
        [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ],
        |b, e| [b[0].min(e.x), b[1].min(e.y), b[2].max(e.x), b[3].max(e.y)],
    )
}

/// The boxes [min x, min y, max x, max y] of the ego centres per block of [`BLOCK_STEPS`] steps,
/// into `out` (cleared first).
pub fn ego_block_boxes(ego: &[EgoStep], out: &mut Vec<[f64; 4]>) {
    out.clear();
    out.extend(ego.chunks(BLOCK_STEPS).map(ego_bbox));
}

/// Whether two boxes [min x, min y, max x, max y] are disjoint.
#[inline(always)]
fn disjoint(a: &[f64; 4], b: &[f64; 4]) -> bool {
    a[2] < b[0] || b[2] < a[0] || a[3] < b[1] || b[3] < a[1]
}

/// The risk of one (candidate, agent).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AgentRisk {
    /// R_ego,j.
    pub ego_risk: f64,
    /// R_obs,j.
    pub agent_risk: f64,
    /// Step of the maximum risk in the most probable mode, -1 when none.
    pub max_risk_step: i64,
    /// Max P over the counted modes and steps.
    pub max_prob: f64,
    /// Max H_obs over the counted modes and the steps with P >= gate_probability.
    pub max_harm: f64,
    /// Max H_ego likewise.
    pub max_ego_harm: f64,
}

/// Per-mode maxima over t of one (candidate, agent, mode).
#[derive(Debug, Clone, Copy)]
struct ModeRisk {
    ego: f64,
    obs: f64,
    step: i64,
    max_prob: f64,
    max_harm: f64,
    max_ego_harm: f64,
}

impl Default for ModeRisk {
    fn default() -> Self {
        ModeRisk {
            ego: 0.0,
            obs: 0.0,
            step: -1,
            max_prob: 0.0,
            max_harm: 0.0,
            max_ego_harm: 0.0,
        }
    }
}

/// The harms (H_ego, H_obs) of a hypothetical crash of the ego at `e` with the agent at `a`, each
/// raised to the table's harm floor.
#[inline(always)]
fn step_harm(e: &EgoStep, a: &AgentStep, table: &AgentTable, info: &AgentInfo) -> (f64, f64) {
    let ego_party = Party {
        position: [e.x, e.y],
        yaw: e.yaw,
        velocity: e.velocity(),
        mass: table.ego_mass,
        protected: table.ego_protected,
    };
    let other = Party {
        position: a.mean,
        yaw: a.yaw,
        velocity: a.velocity,
        mass: info.mass,
        protected: info.protected,
    };
    let (h_ego, h_obs) = crash_harm_with_headings(
        table.harm_model,
        &ego_party,
        [e.cos, e.sin],
        &other,
        a.heading,
    );
    (h_ego.max(table.harm_floor), h_obs.max(table.harm_floor))
}

/// The exhaustive reference of [`mode_risk`]: P at every step.
#[inline(always)]
fn mode_risk_exhaustive(
    ego: &[EgoStep],
    table: &AgentTable,
    info: &AgentInfo,
    track: &[AgentStep],
    config: &RiskConfig,
) -> ModeRisk {
    let mut out = ModeRisk::default();
    let mut best = -1.0;
    let g = table.gate.gate_probability;
    for (t, (e, a)) in ego.iter().zip(track).enumerate() {
        let p = probability(e, &table.footprint, a, &table.gate, config);
        if p > out.max_prob {
            out.max_prob = p;
        }
        if p < g {
            continue;
        }
        let (h_ego, h_obs) = step_harm(e, a, table, info);
        let (r_ego, r_obs) = (h_ego * p, h_obs * p);
        out.ego = out.ego.max(r_ego);
        out.obs = out.obs.max(r_obs);
        out.max_harm = out.max_harm.max(h_obs);
        out.max_ego_harm = out.max_ego_harm.max(h_ego);
        let r = r_ego.max(r_obs);
        if r > best {
            best = r;
            out.step = t as i64;
        }
    }
    out
}

/// One step of a track that the gate does not prove to have P = 0.
#[derive(Debug, Clone, Copy)]
struct LiveStep {
    /// Upper bound on the computed P ([`paper_bound`]).
    ub: f64,
    /// max(H_ego, H_obs) ub when ub >= gate_probability, else ub - 2 < 0 (the step can only raise
    /// `max_prob`; visited last, by descending ub).
    key: f64,
    h_ego: f64,
    h_obs: f64,
    t: u32,
    /// Its [`Prepared`] in `Scratch::prepared`.
    slot: u32,
}

/// One track's live steps and their [`Prepared`] gate results (computed once for the bound, the
/// proof and the exact P), reused from track to track.
#[derive(Debug, Default)]
struct TrackBuffers {
    live: Vec<LiveStep>,
    prepared: Vec<Prepared>,
    /// The step of each `prepared` entry.
    steps: Vec<u32>,
    /// The kept points of every `prepared` entry, in order, with what their bounds need ...
    points: Vec<PointBound>,
    /// ... and their terms of the bound ([`PointBound::value`]).
    point_values: Vec<f64>,
}

impl TrackBuffers {
    /// The [`Prepared`] gate results of a live step.
    #[inline(always)]
    fn prepared(&self, s: &LiveStep) -> &Prepared {
        &self.prepared[s.slot as usize]
    }
}

/// Reusable buffers, kept by one thread across the candidates it scores, and its work counts.
#[derive(Debug, Default)]
pub struct Scratch {
    track: TrackBuffers,
    /// The candidate's ego boxes per block ([`ego_block_boxes`]).
    ego_blocks: Vec<[f64; 4]>,
    /// How much work the branch and bound did (for benchmarks and profiles).
    pub counts: WorkCounts,
}

/// Work counts of the branch and bound.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct WorkCounts {
    /// (c, j, m, t) whose bound is not 0 (not gated).
    pub live: u64,
    /// Exact probabilities computed.
    pub exact: u64,
    /// Steps settled by [`Prepared::proves_gate`] instead of an exact probability.
    pub proven: u64,
}

/// Whether the exact P of a live step can still change one of the maxima of its track, given what
/// is already known (`out`, and `best` the largest max(H_ego P, H_obs P) so far): the one rule of the
/// branch and bound. With `ub` >= the computed P and monotone rounding (h p <= h ub for p <= ub), a
/// step for which this is `No` cannot change any result; for `GateOnly` only whether P >= gate
/// matters (it may raise one of the harm maxima, nothing else).
#[inline(always)]
fn step_can_change(s: &LiveStep, out: &ModeRisk, best: f64, g: f64, need_step: bool) -> Change {
    if s.ub > out.max_prob {
        return Change::Yes;
    }
    if s.ub < g {
        return Change::No;
    }
    let rb = (s.h_ego * s.ub).max(s.h_obs * s.ub);
    if s.h_ego * s.ub > out.ego
        || s.h_obs * s.ub > out.obs
        || (need_step && (rb > best || (rb == best && (s.t as i64) < out.step)))
    {
        Change::Yes
    } else if s.h_obs > out.max_harm || s.h_ego > out.max_ego_harm {
        Change::GateOnly
    } else {
        Change::No
    }
}

/// What the exact P of a live step could still change ([`step_can_change`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Change {
    No,
    /// Only the harm maxima, through whether P >= gate.
    GateOnly,
    Yes,
}

/// [`mode_risk_exhaustive`] by branch and bound over t (`Paper` mode), bit for bit the same result.
///
/// Blocks of [`BLOCK_STEPS`] steps whose ego box misses the agent's inflated box are skipped whole
/// (every step there is coarse-gated). Every other step is prepared once ([`Prepared`]) and gets the
/// cheap bound UB_t >= P_t of [`Prepared::bound`] (and, when UB_t >= gate, its harms); the exact P is
/// then computed, in descending order of max(H_ego, H_obs) UB_t (then t),
/// only at the steps that can still change one of the maxima given what is already known:
/// UB_t > max P; or UB_t >= gate and one of H_ego UB_t > R_ego, H_obs UB_t > R_obs, H_obs > the
/// confirmed max harm, H_ego > the confirmed max ego harm, or (top mode) a step that can beat the
/// current argmax under the exhaustive first-on-ties rule. Every result is a maximum (or the
/// first-index argmax) of values computed exactly as the exhaustive loop computes them, and
/// rounding is monotone (h p <= h UB for p <= UB), so the skipped steps cannot change any bit. A
/// step that can only change the harm maxima (through P >= gate) is settled without the integral
/// when [`Prepared::proves_gate`] proves P >= gate.
///
/// The two halves are [`prepare_track`] and [`Walk`]; [`group_risk_on`] runs the same walks for
/// several candidates side by side so that their exact integrals share vector lanes.
#[inline(always)]
fn mode_risk<L: Lanes>(
    ego: &[EgoStep],
    table: &AgentTable,
    (j, m): (usize, usize),
    config: &RiskConfig,
    need_step: bool,
    scratch: &mut Scratch,
) -> ModeRisk {
    let buf = &mut scratch.track;
    prepare_track::<L>(ego, &scratch.ego_blocks, table, (j, m), config, buf);
    let mut walk = Walk::new(need_step);
    let track = table.track(j, m);
    while let Some(i) = walk.next_exact(buf, table, track, &mut scratch.counts) {
        let s = &buf.live[i];
        let p = buf
            .prepared(s)
            .probability(&table.footprint, config.combine);
        scratch.counts.exact += 1;
        walk.apply(s, p, table.gate.gate_probability);
    }
    scratch.counts.live += buf.live.len() as u64;
    walk.out
}

/// The first half of [`mode_risk`]: the live steps of the (j, m) track against one candidate (its
/// `ego` steps and their block boxes `ego_blocks`), prepared, bounded and sorted into `buf`.
///
/// The steps the coarse gate lets through go through the frame and the fine gates four at a time, one
/// per vector lane (`Lanes::past_coarse4`; the last one to three one by one): the same operations
/// per step as [`Prepared::new`], so the same bits.
///
/// The cheap bound runs over the whole track's kept points at once ([`point_bounds`]): one step has
/// 1-3 of them (2.4-2.8 on average on the benchmark workloads), so four-lane loops over one step's
/// points leave a third of their lanes idle and computed both exponentials of every point where
/// one is read; the track's points fill the lanes and each gets only the exponentials its bound
/// reads. Same operations per point as [`Prepared::bound`], so the same bits.
#[inline(always)]
fn prepare_track<L: Lanes>(
    ego: &[EgoStep],
    ego_blocks: &[[f64; 4]],
    table: &AgentTable,
    (j, m): (usize, usize),
    config: &RiskConfig,
    buf: &mut TrackBuffers,
) {
    let info = &table.agents[j];
    let track = table.track(j, m);
    let reach = table.block_reach(j, m);
    let g = table.gate.gate_probability;
    let fp = &table.footprint;
    buf.live.clear();
    buf.prepared.clear();
    buf.steps.clear();
    buf.points.clear();
    // The steps past the coarse gate, four at a time through the frame and the fine gates.
    let mut pending = [0usize; 4];
    let mut n = 0;
    for (b, (eb, rb)) in ego_blocks.iter().zip(reach).enumerate() {
        if disjoint(eb, rb) {
            continue; // every step of the block is coarse-gated (ub = 0)
        }
        let steps = b * BLOCK_STEPS..((b + 1) * BLOCK_STEPS).min(ego.len());
        for t in steps {
            if track[t].coarse_gated(ego[t].x, ego[t].y) {
                continue;
            }
            pending[n] = t;
            n += 1;
            if n == 4 {
                let [t0, t1, t2, t3] = pending;
                L::past_coarse4(
                    [&ego[t0], &ego[t1], &ego[t2], &ego[t3]],
                    [&track[t0], &track[t1], &track[t2], &track[t3]],
                    [t0 as u32, t1 as u32, t2 as u32, t3 as u32],
                    fp,
                    &table.gate,
                    (&mut buf.prepared, &mut buf.steps),
                );
                n = 0;
            }
        }
    }
    for &t in &pending[..n] {
        if let Some(prepared) = Prepared::past_coarse(&ego[t], fp, &track[t], &table.gate) {
            buf.prepared.push(prepared);
            buf.steps.push(t as u32);
        }
    }
    // The bound inputs in a pass of their own over the kept steps, not inside the gate loop above:
    // two tight loops ran 4-8 % faster than one on the planning cycles, 5-6 % on the workloads
    // (session 26; the same operations per step, in the same order of points, so the same bits).
    for (prepared, &t) in buf.prepared.iter().zip(&buf.steps) {
        let a = &track[t as usize];
        let inputs = prepared.bound_inputs(fp, a);
        for l in 0..prepared.kept() {
            buf.points
                .push(PointBound::new(inputs.z2[l], inputs.density_arg[l], a));
        }
    }
    point_bounds::<L>(&buf.points, &mut buf.point_values);
    let mut first = 0;
    for (slot, (prepared, &t)) in buf.prepared.iter().zip(&buf.steps).enumerate() {
        let kept = prepared.kept();
        // The points' terms summed in order, as in `Prepared::bound`.
        let mut total = 0.0;
        for v in &buf.point_values[first..first + kept] {
            total += v;
        }
        first += kept;
        let ub = combine_points(total, config.combine);
        let (h_ego, h_obs, key) = if ub >= g {
            let (h_ego, h_obs) = step_harm(&ego[t as usize], &track[t as usize], table, info);
            (h_ego, h_obs, (h_ego * ub).max(h_obs * ub))
        } else {
            (0.0, 0.0, ub - 2.0)
        };
        buf.live.push(LiveStep {
            ub,
            key,
            h_ego,
            h_obs,
            t,
            slot: slot as u32,
        });
    }
    buf.live
        .sort_unstable_by(|a, b| b.key.total_cmp(&a.key).then(a.t.cmp(&b.t)));
}

/// The terms [`PointBound::value`] of `points` into `out` (cleared first), four points per lane
/// loop: each point's one exponential in the first [`Lanes::exp4_exact`] (the half-plane bound's when
/// that is read, else the density bound's), a second one only for the lanes of a group of four
/// that read both (their density exponentials).
#[inline(always)]
fn point_bounds<L: Lanes>(points: &[PointBound], out: &mut Vec<f64>) {
    out.clear();
    let mut chunks = points.chunks_exact(4);
    for chunk in &mut chunks {
        let chunk: &[PointBound; 4] = chunk.try_into().expect("four points");
        out.extend_from_slice(&point_bounds4::<L>(chunk));
    }
    let rest = chunks.remainder();
    if let Some(last) = rest.last() {
        // The last partial group padded with copies of its last point (computed, not kept).
        let mut chunk = [*last; 4];
        chunk[..rest.len()].copy_from_slice(rest);
        out.extend_from_slice(&point_bounds4::<L>(&chunk)[..rest.len()]);
    }
}

/// [`point_bounds`] of four points, in fixed-size lane loops (every lane's tail bound computed,
/// read only where the point takes it).
#[inline(always)]
fn point_bounds4<L: Lanes>(chunk: &[PointBound; 4]) -> [f64; 4] {
    let mut z = [0.0; 4];
    let mut first_arg = [0.0; 4];
    let mut density_arg = [0.0; 4];
    let mut half_plane = [false; 4];
    let mut both = false;
    for l in 0..4 {
        let p = &chunk[l];
        z[l] = p.z2.sqrt();
        half_plane[l] = p.needs_half_plane();
        density_arg[l] = p.density_arg;
        first_arg[l] = if half_plane[l] {
            -0.5 * z[l] * z[l]
        } else {
            p.density_arg
        };
        both |= half_plane[l] && p.needs_density();
    }
    let first = L::exp4_exact(first_arg);
    let second = if both {
        L::exp4_exact(density_arg)
    } else {
        [0.0; 4]
    };
    let mut tail = [0.0; 4];
    for l in 0..4 {
        tail[l] = tail_bound_from(z[l], first[l]);
    }
    let mut out = [0.0; 4];
    for l in 0..4 {
        out[l] = if half_plane[l] {
            chunk[l].value(tail[l], second[l])
        } else {
            chunk[l].value(1.0, first[l])
        };
    }
    out
}

/// The second half of [`mode_risk`]: the walk down one track's sorted live steps, as a state that
/// stops at every step whose exact P is needed ([`Walk::next_exact`]) and takes that P in
/// ([`Walk::apply`]), so that the caller decides how the integral is computed.
#[derive(Debug, Clone, Copy)]
struct Walk {
    out: ModeRisk,
    /// The largest max(H_ego P, H_obs P) so far (-1 before any).
    best: f64,
    /// The next live step to look at.
    next: usize,
    /// Whether the argmax step is a result (the top mode).
    need_step: bool,
}

impl Walk {
    fn new(need_step: bool) -> Self {
        Walk {
            out: ModeRisk::default(),
            best: -1.0,
            next: 0,
            need_step,
        }
    }

    /// The index in `buf.live` of the next step whose exact P can change a result, settling the
    /// steps before it that cannot (or whose only possible change, P >= gate, is proven); `None`
    /// when the track is done.
    #[inline(always)]
    fn next_exact(
        &mut self,
        buf: &TrackBuffers,
        table: &AgentTable,
        track: &[AgentStep],
        counts: &mut WorkCounts,
    ) -> Option<usize> {
        let g = table.gate.gate_probability;
        while self.next < buf.live.len() {
            let i = self.next;
            let s = &buf.live[i];
            match step_can_change(s, &self.out, self.best, g, self.need_step) {
                Change::No => {}
                Change::GateOnly
                    if buf.prepared(s).proves_gate(
                        &table.footprint,
                        &track[s.t as usize],
                        &table.gate,
                    ) =>
                {
                    // P >= gate is proven and nothing else can change (P <= ub <= max P, the
                    // risk products and the argmax stay): exactly what `apply` would do with the
                    // exact P.
                    self.out.max_harm = self.out.max_harm.max(s.h_obs);
                    self.out.max_ego_harm = self.out.max_ego_harm.max(s.h_ego);
                    counts.proven += 1;
                }
                _ => return Some(i),
            }
            self.next += 1;
        }
        None
    }

    /// Take the exact P of the step [`Walk::next_exact`] returned (`s`) into the maxima, and move
    /// past it.
    #[inline(always)]
    fn apply(&mut self, s: &LiveStep, p: f64, g: f64) {
        self.next += 1;
        let out = &mut self.out;
        if p > out.max_prob {
            out.max_prob = p;
        }
        if p < g {
            return;
        }
        let (r_ego, r_obs) = (s.h_ego * p, s.h_obs * p);
        out.ego = out.ego.max(r_ego);
        out.obs = out.obs.max(r_obs);
        out.max_harm = out.max_harm.max(s.h_obs);
        out.max_ego_harm = out.max_ego_harm.max(s.h_ego);
        let r = r_ego.max(r_obs);
        if r > self.best || (r == self.best && (s.t as i64) < out.step) {
            self.best = r;
            out.step = s.t as i64;
        }
    }
}

/// Mode m's maxima into agent j's risk `r` (weighted by p_m for `expected`), in the order
/// [`candidate_risk_body`] and [`group_risk_body`] both use.
#[inline(always)]
fn fold_mode(r: &mut AgentRisk, mr: &ModeRisk, info: &AgentInfo, m: usize, config: &RiskConfig) {
    let w = match config.modes {
        ModeAggregation::Expected => info.mode_weights[m],
        ModeAggregation::Top => 1.0,
    };
    r.ego_risk += w * mr.ego;
    r.agent_risk += w * mr.obs;
    r.max_prob = r.max_prob.max(mr.max_prob);
    r.max_harm = r.max_harm.max(mr.max_harm);
    r.max_ego_harm = r.max_ego_harm.max(mr.max_ego_harm);
    if m == info.top_mode {
        r.max_risk_step = mr.step;
    }
}

/// The per-agent risks of one candidate, written into `out` (cleared first).
pub fn candidate_risk(
    ego: &[EgoStep],
    table: &AgentTable,
    config: &RiskConfig,
    out: &mut Vec<AgentRisk>,
) {
    candidate_risk_with(ego, table, config, false, &mut Scratch::default(), out);
}

/// [`candidate_risk`] with a choice of the exhaustive reference (`exhaustive`, P at every step) or
/// the branch and bound over t (the default; `Paper` mode only, `Etp` is always exhaustive), and
/// reusable buffers. Both give the same bits.
pub fn candidate_risk_with(
    ego: &[EgoStep],
    table: &AgentTable,
    config: &RiskConfig,
    exhaustive: bool,
    scratch: &mut Scratch,
    out: &mut Vec<AgentRisk>,
) {
    candidate_risk_on(
        Isa::detected(),
        ego,
        table,
        config,
        exhaustive,
        scratch,
        out,
    );
}

/// [`candidate_risk_with`] on a chosen instruction set (one of [`Isa::available`]; a level the CPU
/// lacks falls back to the best one it has). Every level gives the same bits.
pub fn candidate_risk_on(
    isa: Isa,
    ego: &[EgoStep],
    table: &AgentTable,
    config: &RiskConfig,
    exhaustive: bool,
    scratch: &mut Scratch,
    out: &mut Vec<AgentRisk>,
) {
    let isa = isa.min(Isa::best());
    match isa {
        // One candidate has no lanes to share: AVX-512 runs the AVX2 build (see `crate::isa`).
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Isa::available` confirmed the CPU features these builds use.
        Isa::Avx2 | Isa::Avx512Auto | Isa::Avx512 => unsafe {
            candidate_risk_avx2(ego, table, config, exhaustive, scratch, out)
        },
        _ => candidate_risk_body::<Portable>(ego, table, config, exhaustive, scratch, out),
    }
}

/// The AVX2 + FMA build of [`candidate_risk_body`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn candidate_risk_avx2(
    ego: &[EgoStep],
    table: &AgentTable,
    config: &RiskConfig,
    exhaustive: bool,
    scratch: &mut Scratch,
    out: &mut Vec<AgentRisk>,
) {
    candidate_risk_body::<Avx2Lanes>(ego, table, config, exhaustive, scratch, out)
}

/// The body of [`candidate_risk_with`]; everything it calls in the hot path is
/// `#[inline(always)]`, so each instruction-set build compiles all of it.
#[inline(always)]
fn candidate_risk_body<L: Lanes>(
    ego: &[EgoStep],
    table: &AgentTable,
    config: &RiskConfig,
    exhaustive: bool,
    scratch: &mut Scratch,
    out: &mut Vec<AgentRisk>,
) {
    let exhaustive = exhaustive || config.probability_mode != ProbabilityMode::Paper;
    out.clear();
    let bbox = ego_bbox(ego);
    if !exhaustive {
        ego_block_boxes(ego, &mut scratch.ego_blocks);
    }

    for j in 0..table.n_agents {
        let mut r = AgentRisk {
            max_risk_step: -1,
            ..AgentRisk::default()
        };
        if !table.out_of_reach(j, &bbox) {
            let info = &table.agents[j];
            for m in 0..table.n_modes {
                if !table.counts(j, m, config.modes) {
                    continue;
                }
                let mr = if exhaustive {
                    mode_risk_exhaustive(ego, table, info, table.track(j, m), config)
                } else {
                    mode_risk::<L>(ego, table, (j, m), config, m == info.top_mode, scratch)
                };
                fold_mode(&mut r, &mr, info, m, config);
            }
        }
        out.push(r);
    }
}

/// Candidates scored side by side by [`group_risk_on`]: one per lane of the batched series kernel.
pub const GROUP: usize = SERIES_LANES;

/// Fewer series integrals than this in one round of [`group_risk_body`] are computed one at a
/// time: a batch of eight on AVX-512 costs about as much as five single elements of the AVX2 build
/// (`series_batch` example: 110 against 180-230 ns per element on recorded planning integrals),
/// so below that it loses. Either way gives the same bits.
const MIN_BATCH: usize = 5;

/// Reusable buffers of [`group_risk_on`], kept by one thread across the groups it scores: one
/// [`Scratch`] per lane.
#[derive(Debug, Default)]
pub struct GroupScratch {
    lanes: Vec<Scratch>,
    /// [`Isa::Avx512Auto`]: whether the next group runs side by side (the group before needed at
    /// least [`WIDE_MIN_EXACT`] exact integrals per candidate).
    wide_next: bool,
}

impl GroupScratch {
    /// Whether [`Isa::Avx512Auto`] scores the next group given these buffers side by side with the
    /// AVX-512 series batch (the last group needed at least [`WIDE_MIN_EXACT`] exact integrals per
    /// candidate).
    pub fn side_by_side_next(&self) -> bool {
        self.wide_next
    }

    /// Lane l's work counts, reset to zero.
    pub fn take_counts(&mut self, l: usize) -> WorkCounts {
        self.lanes
            .get_mut(l)
            .map(|s| std::mem::take(&mut s.counts))
            .unwrap_or_default()
    }
}

/// Where one candidate of a group stands in its walk over the (agent, mode) tracks, in the order
/// of [`candidate_risk_body`] (j, then m).
struct LaneState {
    bbox: [f64; 4],
    j: usize,
    m: usize,
    /// Agent j's risk so far (its modes before m folded in).
    risk: AgentRisk,
    /// Whether agent j has been opened (`risk` reset, `in_reach` set).
    open: bool,
    in_reach: bool,
    /// The walk of track (j, m), when one is under way.
    walk: Option<Walk>,
}

impl LaneState {
    fn new(ego: &[EgoStep]) -> Self {
        LaneState {
            bbox: ego_bbox(ego),
            j: 0,
            m: 0,
            risk: AgentRisk::default(),
            open: false,
            in_reach: false,
            walk: None,
        }
    }

    /// Run the lane's walks up to the next step that needs an exact P and return its index in
    /// `buf.track.live` (the track is `(self.j, self.m)`), finishing tracks and agents on the way
    /// (their risks pushed into `out`); `None` when every agent is done (and on every later call).
    #[inline(always)]
    fn next_exact<L: Lanes>(
        &mut self,
        ego: &[EgoStep],
        table: &AgentTable,
        config: &RiskConfig,
        buf: &mut Scratch,
        out: &mut Vec<AgentRisk>,
    ) -> Option<usize> {
        loop {
            if let Some(walk) = &mut self.walk {
                let track = table.track(self.j, self.m);
                if let Some(i) = walk.next_exact(&buf.track, table, track, &mut buf.counts) {
                    return Some(i);
                }
                buf.counts.live += buf.track.live.len() as u64;
                let mr = walk.out;
                self.walk = None;
                fold_mode(&mut self.risk, &mr, &table.agents[self.j], self.m, config);
                self.m += 1;
            }
            if self.j == table.n_agents {
                return None;
            }
            if !self.open {
                self.open = true;
                self.risk = AgentRisk {
                    max_risk_step: -1,
                    ..AgentRisk::default()
                };
                self.in_reach = !table.out_of_reach(self.j, &self.bbox);
            }
            if self.in_reach {
                while self.m < table.n_modes && !table.counts(self.j, self.m, config.modes) {
                    self.m += 1;
                }
            } else {
                self.m = table.n_modes;
            }
            if self.m < table.n_modes {
                let (j, m) = (self.j, self.m);
                prepare_track::<L>(ego, &buf.ego_blocks, table, (j, m), config, &mut buf.track);
                self.walk = Some(Walk::new(m == table.agents[j].top_mode));
            } else {
                out.push(self.risk);
                self.j += 1;
                self.m = 0;
                self.open = false;
            }
        }
    }
}

/// [`candidate_risk_with`] for up to [`GROUP`] candidates at once (`egos[l]` into `outs[l]`), bit
/// for bit the same per candidate (and the same for every instruction set).
///
/// On [`Isa::Avx512`] (and on [`Isa::Avx512Auto`] for a group after one whose candidates needed at
/// least [`WIDE_MIN_EXACT`] exact integrals each) each candidate runs its own branch and bound, step
/// for step as alone, but they advance in rounds, each to its next step that needs an exact P, and
/// the round's tetrachoric-series integrals run in the eight lanes of one AVX-512
/// [`crate::bvn::tetrachoric_batch_avx512`] (near-one and degenerate ones, and rounds with fewer
/// than `MIN_BATCH` (five), one at a time); the branch and bound itself is the AVX2 build (a 512-bit
/// build of it was 7-19 % slower on the Xeon we measured). Below AVX-512 (where a batch over two
/// 256-bit halves did not beat one element at a time: the one-element kernel already fills 256-bit
/// lanes with its twelve limits), and for the exhaustive reference and the `etp` mode, the
/// candidates run one after the other.
///
/// # Panics
/// When `egos` holds more than [`GROUP`] candidates or `outs` is not as long as `egos` (the
/// scoring call, its one caller, passes groups of at most [`GROUP`]).
pub fn group_risk_on(
    isa: Isa,
    egos: &[Vec<EgoStep>],
    table: &AgentTable,
    config: &RiskConfig,
    exhaustive: bool,
    scratch: &mut GroupScratch,
    outs: &mut [Vec<AgentRisk>],
) {
    assert!(egos.len() <= GROUP && outs.len() == egos.len());
    let isa = isa.min(Isa::best());
    let args = (egos, table, config, exhaustive);
    match isa {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Isa::available` confirmed the CPU features these builds use.
        Isa::Avx512 => unsafe { group_risk_avx2(args, true, scratch, outs) },
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512Auto => {
            let exact = |s: &GroupScratch| s.lanes.iter().map(|l| l.counts.exact).sum::<u64>();
            let before = exact(scratch);
            let wide = scratch.wide_next;
            // SAFETY: as above.
            unsafe { group_risk_avx2(args, wide, scratch, outs) };
            scratch.wide_next = exact(scratch) - before >= WIDE_MIN_EXACT * egos.len() as u64;
        }
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above.
        Isa::Avx2 => unsafe { group_risk_avx2(args, false, scratch, outs) },
        _ => group_risk_body::<Portable>(args, false, scratch, outs),
    }
}

/// The arguments [`group_risk_on`] passes down: the candidates' ego steps, the agent table, the
/// configuration and whether to run the exhaustive reference.
type GroupArgs<'a> = (&'a [Vec<EgoStep>], &'a AgentTable, &'a RiskConfig, bool);

/// The AVX2 + FMA build of [`group_risk_body`] (`wide`: batch the series on AVX-512).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn group_risk_avx2(
    args: GroupArgs<'_>,
    wide: bool,
    scratch: &mut GroupScratch,
    outs: &mut [Vec<AgentRisk>],
) {
    group_risk_body::<Avx2Lanes>(args, wide, scratch, outs)
}

/// The body of [`group_risk_on`] (everything in its hot path `#[inline(always)]`, like
/// [`candidate_risk_body`]); `wide`: the candidates side by side with the series batched on
/// AVX-512 (the caller has checked the CPU), else one after the other.
#[inline(always)]
fn group_risk_body<L: Lanes>(
    (egos, table, config, exhaustive): GroupArgs<'_>,
    wide: bool,
    scratch: &mut GroupScratch,
    outs: &mut [Vec<AgentRisk>],
) {
    let n = egos.len();
    if scratch.lanes.len() < n {
        scratch.lanes.resize_with(n, Scratch::default);
    }
    let lanes = &mut scratch.lanes[..n];
    if !wide || exhaustive || config.probability_mode != ProbabilityMode::Paper {
        for ((ego, out), buf) in egos.iter().zip(outs.iter_mut()).zip(lanes.iter_mut()) {
            candidate_risk_body::<L>(ego, table, config, exhaustive, buf, out);
        }
        return;
    }
    let mut states: Vec<LaneState> = egos.iter().map(|e| LaneState::new(e)).collect();
    for ((ego, out), buf) in egos.iter().zip(outs.iter_mut()).zip(lanes.iter_mut()) {
        out.clear();
        ego_block_boxes(ego, &mut buf.ego_blocks);
    }
    let (fp, combine, g) = (
        &table.footprint,
        config.combine,
        table.gate.gate_probability,
    );
    // Reused from round to round (a lane out of the batch gets n = 0: no terms, zeros).
    let mut elements = [SeriesElement::default(); GROUP];
    loop {
        // Every lane to its next exact P.
        let mut request = [usize::MAX; GROUP];
        let mut any = false;
        for l in 0..n {
            if let Some(i) =
                states[l].next_exact::<L>(&egos[l], table, config, &mut lanes[l], &mut outs[l])
            {
                request[l] = i;
                any = true;
            }
        }
        if !any {
            break;
        }
        // The round's integrals: the series ones batched when there are enough of them.
        let mut p = [0.0; GROUP];
        let mut in_batch = [false; GROUP];
        let mut n_series = 0;
        for l in 0..GROUP {
            elements[l].n = 0;
            if l >= n || request[l] == usize::MAX {
                continue;
            }
            let track = &lanes[l].track;
            let prepared = track.prepared(&track.live[request[l]]);
            match prepared.series_element(fp) {
                Some(e) => {
                    elements[l] = e;
                    in_batch[l] = true;
                    n_series += 1;
                }
                None => p[l] = prepared.probability(fp, combine),
            }
        }
        let batch = (n_series >= MIN_BATCH).then(|| {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `wide` is only set on CPUs with AVX-512 (`group_risk_on`).
            let values = unsafe { tetrachoric_batch_avx512(&elements) };
            #[cfg(not(target_arch = "x86_64"))]
            let values = crate::bvn::tetrachoric_batch(&elements);
            values
        });
        for l in 0..n {
            if in_batch[l] {
                let track = &lanes[l].track;
                let prepared = track.prepared(&track.live[request[l]]);
                p[l] = match &batch {
                    Some(values) => prepared.from_series(&values[l], combine),
                    None => prepared.probability(fp, combine),
                };
            }
        }
        for l in 0..n {
            if request[l] == usize::MAX {
                continue;
            }
            let buf = &mut lanes[l];
            buf.counts.exact += 1;
            let s = buf.track.live[request[l]];
            if let Some(walk) = &mut states[l].walk {
                walk.apply(&s, p[l], g);
            }
        }
    }
}

/// P(c, j, m, t) of one candidate for every (j, m, t), row-major into `out` (length N M T).
pub fn candidate_probabilities(
    ego: &[EgoStep],
    table: &AgentTable,
    config: &RiskConfig,
    out: &mut [f64],
) {
    match Isa::detected() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `Isa::detected` only returns levels the CPU has.
        Isa::Avx2 | Isa::Avx512Auto | Isa::Avx512 => unsafe {
            candidate_probabilities_avx2(ego, table, config, out)
        },
        _ => candidate_probabilities_body(ego, table, config, out),
    }
}

/// The AVX2 + FMA build of [`candidate_probabilities_body`] (the kernels' polynomials use `mul_add`,
/// one instruction here and a libm call in the baseline build).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn candidate_probabilities_avx2(
    ego: &[EgoStep],
    table: &AgentTable,
    config: &RiskConfig,
    out: &mut [f64],
) {
    candidate_probabilities_body(ego, table, config, out)
}

#[inline(always)]
fn candidate_probabilities_body(
    ego: &[EgoStep],
    table: &AgentTable,
    config: &RiskConfig,
    out: &mut [f64],
) {
    let bbox = ego_bbox(ego);
    for j in 0..table.n_agents {
        let skip = table.out_of_reach(j, &bbox);
        for m in 0..table.n_modes {
            let base = (j * table.n_modes + m) * table.n_steps;
            let track = table.track(j, m);
            for (t, (e, a)) in ego.iter().zip(track).enumerate() {
                out[base + t] = if skip {
                    0.0
                } else {
                    probability(e, &table.footprint, a, &table.gate, config)
                };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Combine;
    use crate::test_support::Xorshift;

    #[test]
    fn track_point_bounds_are_the_step_bounds_bit_for_bit() {
        // Random agent steps near, beside and far from the ego, with wide, thin, tilted, singular and
        // zero covariances: the track-wide four-lane bounds (`point_bounds`, both exponentials only
        // where read) against `Prepared::bound` one step at a time.
        let mut rng = Xorshift(7);
        for combine in [Combine::Mean, Combine::Sum] {
            let config = RiskConfig {
                combine,
                ..RiskConfig::default()
            };
            let gate = Gate::new(&config);
            let fp = Footprint::new(4.5, 1.8, config.probability_mode);
            let mut steps = Vec::new();
            let mut prepared = Vec::new();
            for i in 0..20_000 {
                let (ego, a) = crate::test_support::random_step_pair(&mut rng, i, &fp, &gate);
                if let Some(p) = Prepared::new(&ego, &fp, &a, &gate) {
                    steps.push(a);
                    prepared.push(p);
                }
            }
            assert!(prepared.len() > 5_000, "{} live steps", prepared.len());
            let mut points = Vec::new();
            for (p, a) in prepared.iter().zip(&steps) {
                let inputs = p.bound_inputs(&fp, a);
                for l in 0..p.kept() {
                    points.push(PointBound::new(inputs.z2[l], inputs.density_arg[l], a));
                }
            }
            let mut values = Vec::new();
            point_bounds::<Portable>(&points, &mut values);
            let mut first = 0;
            for (p, a) in prepared.iter().zip(&steps) {
                let mut total = 0.0;
                for v in &values[first..first + p.kept()] {
                    total += v;
                }
                first += p.kept();
                let want = p.bound(&fp, a, combine);
                assert_eq!(combine_points(total, combine).to_bits(), want.to_bits());
            }
            assert_eq!(first, values.len());
        }
    }
}

//! The scoring entry points: [`score`] (everything) and [`collision_probability`] (P alone).
//!
//! Both validate the config and the scene first (no work starts on bad input), build the
//! candidate-independent [`AgentTable`] once, then run the candidates in parallel on the fork-safe
//! pool of [`crate::pool`]. Each candidate is computed entirely by one thread with no reduction
//! across candidates, so the results are bit-identical for any thread count.

use ndarray::Array4;
use rayon::prelude::*;

use crate::config::RiskConfig;
use crate::costs::{ethical_costs, planner_terms};
use crate::error::RiskError;
use crate::geometry::{Obb, ReferencePath, RoadBoundary};
use crate::harm::boundary_harm;
use crate::input::{Dims, Scene};
use crate::isa::Isa;
use crate::pool::thread_pool;
use crate::probability::EgoStep;
use crate::risk::{
    AgentRisk, AgentTable, GROUP, GroupScratch, WorkCounts, candidate_probabilities, ego_steps,
    group_risk_on,
};
use crate::validity::{
    LEVEL_NOT_SCORED, best_candidate, kinematic_valid, overlaps_mean_agent, risk_free_level,
    risk_level,
};

/// The result of [`score`]. Per-candidate vectors have length C; per-(candidate, agent) vectors are
/// row-major (C, N): element `c * n_agents + j`.
#[derive(Debug, Clone, PartialEq)]
pub struct RiskScores {
    /// C.
    pub n_candidates: usize,
    /// N.
    pub n_agents: usize,
    /// Total cost J = w_risk L_risk + planner terms.
    pub cost: Vec<f64>,
    /// L_risk = w_s c_s + w_c c_c + w_r c_r.
    pub risk_loss: Vec<f64>,
    /// Safety (Bayes) cost c_s.
    pub safety: Vec<f64>,
    /// Care (equality) cost c_c.
    pub care: Vec<f64>,
    /// Responsiveness (maximin) cost c_r.
    pub responsiveness: Vec<f64>,
    /// Boundary harm R_b (0 when the candidate never touches the road boundary).
    pub boundary_harm: Vec<f64>,
    /// First step at which the ego box hits the road boundary, -1 when never.
    pub boundary_step: Vec<i64>,
    /// Validity level: 0 kinematically invalid, 1 overlaps a mean agent box, 2 hits the boundary,
    /// 3 risk above `max_acceptable_risk`, 10 valid.
    pub validity: Vec<i32>,
    /// (C, N) R_ego,j (mode expectation or top mode).
    pub ego_risk: Vec<f64>,
    /// (C, N) R_obs,j.
    pub agent_risk: Vec<f64>,
    /// (C, N) step index t (0-based) of the maximum risk H*P (of the most probable mode), -1 when P is 0 throughout.
    pub max_risk_step: Vec<i64>,
    /// (C, N) max over modes and steps of P.
    pub max_prob: Vec<f64>,
    /// (C, N) max over modes and steps of the agent's harm H_obs.
    pub max_harm: Vec<f64>,
    /// Index of the best candidate: minimum J among the highest validity level present.
    pub best: usize,
}

/// One candidate's results before they are laid out into [`RiskScores`].
pub(crate) struct CandidateResult {
    pub(crate) cost: f64,
    risk_loss: f64,
    safety: f64,
    care: f64,
    responsiveness: f64,
    boundary_harm: f64,
    boundary_step: i64,
    pub(crate) validity: i32,
    risks: Vec<AgentRisk>,
    work: WorkCounts,
}

/// Score every candidate of a scene (spec sections 2–7).
///
/// `num_threads`: the pool size (`None`: `IRPRED_NUM_THREADS`, else the available parallelism).
///
/// # Errors
/// Any [`RiskError`] of [`RiskConfig::validate`] or [`Scene::validate`]; `Config { field: "w_lateral" }`
/// when `w_lateral > 0` without a reference path; `ThreadPool` if the pool cannot be built.
///
/// # Example
/// ```
/// use ndarray::{Array2, Array3, Array4, Array5};
/// use riskcore::{score, AgentType, EgoParams, RiskConfig, Scene};
///
/// // One candidate driving along x at 10 m/s, one car 3 m ahead driving the same way at 5 m/s.
/// let t = 10;
/// let ego = Array3::from_shape_fn((1, t, 4), |(_, s, k)| [s as f64, 0.0, 0.0, 10.0][k]);
/// let means = Array4::from_shape_fn((1, 1, t, 2), |(_, _, s, k)| [6.0 + 0.5 * s as f64, 0.0][k]);
/// let covs = Array5::from_shape_fn((1, 1, t, 2, 2), |(_, _, _, a, b)| if a == b { 0.5 } else { 0.0 });
/// let sizes = Array2::from_shape_vec((1, 2), vec![4.5, 1.8]).unwrap();
/// let scene = Scene {
///     ego_states: ego.view(),
///     ego: EgoParams::default(),
///     agent_means: means.view(),
///     agent_covs: covs.view(),
///     agent_sizes: sizes.view(),
///     agent_types: vec![AgentType::Car],
///     agent_yaws: None,
///     agent_speeds: None,
///     mode_probs: None,
///     agent_masses: None,
///     dt: 0.1,
///     road_boundary: vec![],
///     reference_path: None,
/// };
/// let out = score(&scene, &RiskConfig::default(), Some(1)).unwrap();
/// assert!(out.max_prob[0] > 0.1 && out.ego_risk[0] > 0.0);
/// assert_eq!(out.validity[0], 1); // the mean boxes overlap at the end
/// ```
pub fn score(
    scene: &Scene<'_>,
    config: &RiskConfig,
    num_threads: Option<usize>,
) -> Result<RiskScores, RiskError> {
    score_impl(scene, config, num_threads, false, Isa::detected()).map(|(s, _)| s)
}

/// [`score`] on a chosen instruction set ([`Isa`]; capped at what the CPU has). The results are
/// bit-identical for every level; the tests check that. Not part of the API.
#[doc(hidden)]
pub fn score_on(
    scene: &Scene<'_>,
    config: &RiskConfig,
    num_threads: Option<usize>,
    isa: Isa,
) -> Result<RiskScores, RiskError> {
    score_impl(scene, config, num_threads, false, isa).map(|(s, _)| s)
}

/// [`score`] and the work its branch and bound did (live elements, exact probabilities), for the
/// benchmarks and profiles. Not part of the API.
#[doc(hidden)]
pub fn score_with_counts(
    scene: &Scene<'_>,
    config: &RiskConfig,
    num_threads: Option<usize>,
) -> Result<(RiskScores, WorkCounts), RiskError> {
    score_impl(scene, config, num_threads, false, Isa::detected())
}

/// [`score`] with P evaluated at every (c, j, m, t) instead of the branch and bound over t: the
/// reference that the tests compare [`score`] with, bit for bit. Not part of the API.
#[doc(hidden)]
pub fn score_exhaustive(
    scene: &Scene<'_>,
    config: &RiskConfig,
    num_threads: Option<usize>,
) -> Result<RiskScores, RiskError> {
    score_impl(scene, config, num_threads, true, Isa::detected()).map(|(s, _)| s)
}

fn score_impl(
    scene: &Scene<'_>,
    config: &RiskConfig,
    num_threads: Option<usize>,
    exhaustive: bool,
    isa: Isa,
) -> Result<(RiskScores, WorkCounts), RiskError> {
    with_call(scene, config, num_threads, exhaustive, isa, |call, pool| {
        let n_candidates = call.dims.n_candidates;
        // Groups of GROUP consecutive candidates (fixed by index, so the results do not depend on
        // the thread count) share the series kernel's vector lanes.
        let per_group = |scratch: &mut GroupScratch, g: usize| {
            let indices: Vec<usize> = (g * GROUP..((g + 1) * GROUP).min(n_candidates)).collect();
            score_group(call, scratch, &indices, None)
        };
        let groups: Vec<Vec<CandidateResult>> = pool.install(|| {
            (0..n_candidates.div_ceil(GROUP))
                .into_par_iter()
                .map_init(GroupScratch::default, per_group)
                .collect::<Result<Vec<_>, _>>()
        })?;
        let results: Vec<CandidateResult> = groups.into_iter().flatten().collect();
        Ok(lay_out(call.dims.n_agents, results.iter().map(Some)))
    })
}

/// Validate `config` and `scene`, build what the call's candidates share ([`Call`]: the agent
/// table, the road boundary, the reference path) and its thread pool, and run `f` with them. Every
/// check that can refuse the call runs here, before any candidate is scored.
pub(crate) fn with_call<R>(
    scene: &Scene<'_>,
    config: &RiskConfig,
    num_threads: Option<usize>,
    exhaustive: bool,
    isa: Isa,
    f: impl FnOnce(&Call<'_, '_>, &rayon::ThreadPool) -> Result<R, RiskError>,
) -> Result<R, RiskError> {
    config.validate()?;
    let shapes = scene.check_shapes()?;
    probe_memory(&shapes, "score", None)?;
    let dims = scene.validate()?;
    let table = AgentTable::try_new(scene, &dims, config, "score")?;
    let boundary = RoadBoundary::new(&scene.road_boundary)?;
    let reference = scene
        .reference_path
        .as_ref()
        .map(ReferencePath::new)
        .transpose()?;
    // Fail before any work when the lateral term cannot be computed.
    if config.w_lateral > 0.0 && reference.is_none() {
        planner_terms(&[], scene.dt, config, None)?;
    }
    let pool = thread_pool(num_threads)?;
    let call = Call {
        scene,
        dims: &dims,
        table: &table,
        boundary: &boundary,
        reference: reference.as_ref(),
        config,
        exhaustive,
        isa,
    };
    f(&call, &pool)
}

/// The [`RiskScores`] of a call's candidates, in order, from their results (`None`: a candidate
/// [`crate::select::select`] did not score, laid out as documented there), and the work they did.
pub(crate) fn lay_out<'r>(
    n: usize,
    results: impl ExactSizeIterator<Item = Option<&'r CandidateResult>>,
) -> (RiskScores, WorkCounts) {
    let c = results.len();
    let mut out = RiskScores {
        n_candidates: c,
        n_agents: n,
        cost: Vec::with_capacity(c),
        risk_loss: Vec::with_capacity(c),
        safety: Vec::with_capacity(c),
        care: Vec::with_capacity(c),
        responsiveness: Vec::with_capacity(c),
        boundary_harm: Vec::with_capacity(c),
        boundary_step: Vec::with_capacity(c),
        validity: Vec::with_capacity(c),
        ego_risk: Vec::with_capacity(c * n),
        agent_risk: Vec::with_capacity(c * n),
        max_risk_step: Vec::with_capacity(c * n),
        max_prob: Vec::with_capacity(c * n),
        max_harm: Vec::with_capacity(c * n),
        best: 0,
    };
    let mut work = WorkCounts::default();
    for r in results {
        let Some(r) = r else {
            for v in [
                &mut out.cost,
                &mut out.risk_loss,
                &mut out.safety,
                &mut out.care,
                &mut out.responsiveness,
                &mut out.boundary_harm,
            ] {
                v.push(f64::NAN);
            }
            out.boundary_step.push(-1);
            out.validity.push(LEVEL_NOT_SCORED);
            for v in [
                &mut out.ego_risk,
                &mut out.agent_risk,
                &mut out.max_prob,
                &mut out.max_harm,
            ] {
                v.extend(std::iter::repeat_n(f64::NAN, n));
            }
            out.max_risk_step.extend(std::iter::repeat_n(-1, n));
            continue;
        };
        work.live += r.work.live;
        work.exact += r.work.exact;
        work.proven += r.work.proven;
        out.cost.push(r.cost);
        out.risk_loss.push(r.risk_loss);
        out.safety.push(r.safety);
        out.care.push(r.care);
        out.responsiveness.push(r.responsiveness);
        out.boundary_harm.push(r.boundary_harm);
        out.boundary_step.push(r.boundary_step);
        out.validity.push(r.validity);
        for a in &r.risks {
            out.ego_risk.push(a.ego_risk);
            out.agent_risk.push(a.agent_risk);
            out.max_risk_step.push(a.max_risk_step);
            out.max_prob.push(a.max_prob);
            out.max_harm.push(a.max_harm);
        }
    }
    out.best = best_candidate(&out.validity, &out.cost).unwrap_or(0);
    (out, work)
}

/// Everything one scoring call shares between its candidates.
pub(crate) struct Call<'a, 's> {
    pub(crate) scene: &'a Scene<'s>,
    pub(crate) dims: &'a crate::input::Dims,
    pub(crate) table: &'a AgentTable,
    pub(crate) boundary: &'a RoadBoundary,
    pub(crate) reference: Option<&'a ReferencePath>,
    pub(crate) config: &'a RiskConfig,
    pub(crate) exhaustive: bool,
    pub(crate) isa: Isa,
}

/// The candidates `indices` of a call (at most [`GROUP`]): their risks per agent side by side
/// ([`group_risk_on`]), then each one's costs and validity ([`finish_candidate`]) from its
/// [`CandidateTerms`] (`terms`, indexed by candidate, when already computed; else computed here).
/// Computed entirely by one thread, so results do not depend on the thread count.
pub(crate) fn score_group(
    call: &Call<'_, '_>,
    scratch: &mut GroupScratch,
    indices: &[usize],
    terms: Option<&[CandidateTerms]>,
) -> Result<Vec<CandidateResult>, RiskError> {
    let egos: Vec<Vec<EgoStep>> = indices
        .iter()
        .map(|&c| ego_steps(call.scene, call.dims, c))
        .collect();
    let mut risks: Vec<Vec<AgentRisk>> = indices
        .iter()
        .map(|_| Vec::with_capacity(call.dims.n_agents))
        .collect();
    group_risk_on(
        call.isa,
        &egos,
        call.table,
        call.config,
        call.exhaustive,
        scratch,
        &mut risks,
    );
    egos.iter()
        .zip(indices)
        .zip(risks)
        .enumerate()
        .map(|(l, ((ego, &c), r))| {
            let t = match terms {
                Some(all) => all[c],
                None => candidate_terms(call, ego)?,
            };
            Ok(finish_candidate(call, &t, r, scratch.take_counts(l)))
        })
        .collect()
}

/// What a candidate's cost and validity need besides its risks: the planner terms of J, the road
/// boundary's first hit and harm, and the validity level the checks without risk decide.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct CandidateTerms {
    /// The planner terms of J ([`planner_terms`]): a lower bound of the cost, the rest being
    /// w_risk L_risk >= 0.
    pub(crate) planner: f64,
    /// Boundary harm R_b (0 without a hit).
    pub(crate) r_b: f64,
    /// First step of a boundary hit, -1 when none.
    pub(crate) k_b: i64,
    /// [`risk_free_level`]: 0, 1 or 2, `None` when the level (3 or 10) depends on the risks.
    pub(crate) level: Option<i32>,
}

impl CandidateTerms {
    /// A placeholder for terms not computed yet.
    pub(crate) const UNKNOWN: CandidateTerms = CandidateTerms {
        planner: f64::NAN,
        r_b: f64::NAN,
        k_b: -1,
        level: Some(LEVEL_NOT_SCORED),
    };
}

/// The [`CandidateTerms`] of one candidate (its ego steps `ego`).
pub(crate) fn candidate_terms(
    call: &Call<'_, '_>,
    ego: &[EgoStep],
) -> Result<CandidateTerms, RiskError> {
    let Call {
        scene,
        table,
        boundary,
        reference,
        config,
        ..
    } = *call;
    let (length, width) = (scene.ego.length, scene.ego.width);
    let boxes = ego.iter().map(|e| Obb {
        centre: [e.x, e.y],
        cos: e.cos,
        sin: e.sin,
        half_extents: [0.5 * length, 0.5 * width],
    });
    let hit = boundary.first_hit(boxes);
    let (r_b, k_b) = match hit {
        Some(k) => (boundary_harm(ego[k].speed), k as i64),
        None => (0.0, -1),
    };
    // One hint per candidate: its steps' nearest segments follow each other along the path.
    let hint = std::cell::Cell::new(0);
    let lateral = reference
        .as_ref()
        .map(|r| move |p: [f64; 2]| r.distance_with_hint(p, &hint));
    let lateral_dyn: Option<&dyn Fn([f64; 2]) -> f64> =
        lateral.as_ref().map(|f| f as &dyn Fn([f64; 2]) -> f64);
    let planner = planner_terms(ego, scene.dt, config, lateral_dyn)?;
    let level = risk_free_level(
        kinematic_valid(ego, scene.dt, config),
        overlaps_mean_agent(ego, length, width, table),
        hit.is_some(),
    );
    Ok(CandidateTerms {
        planner,
        r_b,
        k_b,
        level,
    })
}

/// One candidate of a call, its [`CandidateTerms`] and its risks per agent known: ethical costs,
/// total cost and validity.
pub(crate) fn finish_candidate(
    call: &Call<'_, '_>,
    terms: &CandidateTerms,
    risks: Vec<AgentRisk>,
    work: WorkCounts,
) -> CandidateResult {
    let config = call.config;
    let costs = ethical_costs(
        &risks,
        terms.r_b,
        config,
        &mut Vec::with_capacity(call.dims.n_agents + 1),
    );
    let validity = terms.level.unwrap_or_else(|| risk_level(&risks, config));
    CandidateResult {
        cost: config.w_risk * costs.risk_loss + terms.planner,
        risk_loss: costs.risk_loss,
        safety: costs.safety,
        care: costs.care,
        responsiveness: costs.responsiveness,
        boundary_harm: terms.r_b,
        boundary_step: terms.k_b,
        validity,
        risks,
        work,
    }
}

/// A zeroed vector of the product of `dims` elements, allocated fallibly: [`RiskError::Memory`]
/// (never an abort) when the size overflows or the allocator refuses it.
fn alloc_zeroed<T: Clone + Default>(
    arg: &'static str,
    what: &'static str,
    dims: [usize; 4],
) -> Result<Vec<T>, RiskError> {
    let (mut v, len) = crate::error::try_vec_with_capacity(arg, what, &dims)?;
    v.resize(len, T::default());
    Ok(v)
}

/// What [`collision_probability`]'s (C, N, M, T) result is called in a `MemoryError`.
const RESULT_4D: &str = "the result (C, N, M, T)";

/// Ask for a call's large buffers from its extents alone, before any value is read: the agent
/// table, and the (C, N, M, T) result of [`collision_probability`] (`result_4d`) or the outputs of
/// [`score`] (`None`). Reserved and dropped (no page is touched); the buffers are allocated again
/// where they are filled. Until session 39 this came after the value checks, so a zero-stride view
/// of 1e9 candidates read every value (10 s; 2^40 ran for minutes) before the `MemoryError` (spec
/// section 8: "before any work starts").
fn probe_memory(
    dims: &Dims,
    arg: &'static str,
    result_4d: Option<&'static str>,
) -> Result<(), RiskError> {
    let (n, m, t) = (dims.n_agents, dims.n_modes, dims.n_steps);
    crate::error::try_vec_with_capacity::<crate::probability::AgentStep>(
        arg,
        crate::risk::AGENT_TABLE_STEPS,
        &[n, m, t],
    )?;
    match result_4d {
        Some(what) => {
            crate::error::try_vec_with_capacity::<f64>(arg, what, &[dims.n_candidates, n, m, t])?;
        }
        None => reserve_outputs(dims.n_candidates, n)?,
    }
    Ok(())
}

/// Fallibly reserve the per-(candidate, agent) outputs of [`score`] before any work starts.
fn reserve_outputs(c: usize, n: usize) -> Result<(), RiskError> {
    // The outputs (6 arrays of C N values, 10 of C) and the per-candidate results, as one probe:
    // if this much cannot be had, the call fails here instead of aborting half way.
    let per_candidate = 6 * 8 * n + 10 * 8 + std::mem::size_of::<CandidateResult>() + 64 * n;
    let what = "the per-candidate results";
    let bytes = c.checked_mul(per_candidate).ok_or(RiskError::Memory {
        arg: "score",
        what,
        bytes: usize::MAX,
    })?;
    // Reserved, not touched: no page is faulted in, the address space is only asked for.
    Vec::<u8>::new()
        .try_reserve_exact(bytes)
        .map_err(|_| RiskError::Memory {
            arg: "score",
            what,
            bytes,
        })
}

/// The collision probabilities P(c, j, m, t) alone, shape (C, N, M, T), with the same gating as
/// [`score`] (a gated entry is exactly 0 and the true value is below `gate_probability`).
///
/// # Errors
/// As [`score`].
pub fn collision_probability(
    scene: &Scene<'_>,
    config: &RiskConfig,
    num_threads: Option<usize>,
) -> Result<Array4<f64>, RiskError> {
    config.validate()?;
    let shapes = scene.check_shapes()?;
    probe_memory(&shapes, "collision_probability", Some(RESULT_4D))?;
    let dims = scene.validate()?;
    let table = AgentTable::try_new(scene, &dims, config, "collision_probability")?;
    let pool = thread_pool(num_threads)?;
    let block = dims.n_agents * dims.n_modes * dims.n_steps;
    let mut flat = alloc_zeroed::<f64>(
        "collision_probability",
        RESULT_4D,
        [dims.n_candidates, dims.n_agents, dims.n_modes, dims.n_steps],
    )?;
    if block > 0 {
        pool.install(|| {
            flat.par_chunks_mut(block).enumerate().for_each(|(c, row)| {
                let ego = ego_steps(scene, &dims, c);
                candidate_probabilities(&ego, &table, config, row);
            });
        });
    }
    Array4::from_shape_vec(
        (dims.n_candidates, dims.n_agents, dims.n_modes, dims.n_steps),
        flat,
    )
    .map_err(|e| RiskError::Shape {
        arg: "collision_probability",
        expected: e.to_string(),
        got: vec![dims.n_candidates, block],
    })
}

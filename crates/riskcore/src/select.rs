//! Choosing the best candidate without scoring every one: [`select`].
//!
//! A planner needs the best candidate of a cycle, not the risks of every candidate it rejects. The
//! total cost is J = w_risk L_risk + planner terms, with w_risk >= 0 and L_risk >= 0 (every ethical
//! cost is a non-negative combination of risks and harms; the config refuses negative weights), so
//! the planner terms are a lower bound of J; their speed and jerk terms alone
//! ([`crate::costs::speed_terms`]: a few reads of the speed column per candidate, no geometry) are a
//! lower bound of the planner terms. With rounding to nearest, fl(a + b) >= b for a >= 0 and
//! rounding is monotone, so both bounds hold for the computed values too.
//!
//! Phase 1 computes the speed bound of every candidate and goes through the candidates in ascending
//! order of it (then index), in batches: each batch gets its risk-free parts (kinematics, the
//! mean-agent overlap, the road boundary, the planner terms: [`mod@crate::score`]'s own functions), and
//! the candidates of the batch that pass the risk-free checks and whose planner terms can still beat
//! the best level-10 cost found get their risks. It stops when the next speed bound exceeds that cost:
//! any later candidate costs more, or has a lower level. Without a level-10 candidate it runs to the
//! end, so every candidate past the risk-free checks is scored (the winner is then among them, at
//! level 3). Phase 2 runs only when no candidate passes the risk-free checks: the winner is then
//! among the highest risk-free level present, and the same search goes through those candidates by
//! planner terms.
//!
//! Ties follow [`crate::validity::best_candidate`] (lowest index): the orders are (bound, index) and a
//! search stops only when (bound, index) > (best cost, best index). So `select` chooses exactly the
//! candidate [`crate::score()`] chooses, and every candidate it scores has bit for bit the results
//! `score` gives it (the same functions on the same inputs; tests on random scenes, the workloads and
//! the recorded planning cycles). The batches follow a fixed schedule (the first of [`FIRST_BATCH`],
//! then half of what was gone through so far, in whole groups of [`crate::risk::GROUP`]), so which
//! candidates are scored does not depend on the thread count either.
//!
//! Entry points: [`select`] and [`select_on`] (a chosen instruction set; not part of the API).

use rayon::prelude::*;

use crate::config::RiskConfig;
use crate::costs::speed_terms;
use crate::error::RiskError;
use crate::input::Scene;
use crate::isa::Isa;
use crate::risk::{GROUP, GroupScratch, WorkCounts, derived_ego_speeds, ego_steps};
use crate::score::{
    Call, CandidateResult, CandidateTerms, RiskScores, candidate_terms, lay_out, score_group,
    with_call,
};
use crate::validity::LEVEL_VALID;

/// The first batch of candidates [`select`] scores: four groups of the side-by-side kernel, enough
/// for two threads to share.
pub const FIRST_BATCH: usize = 4 * GROUP;

/// Candidates per task of the speed bounds (a few reads each: one rayon task is worth hundreds).
const BOUNDS_PER_TASK: usize = 512;

/// Candidates per task of the risk-free terms (a few microseconds each).
const TERMS_PER_TASK: usize = 8;

/// The result of [`select`].
#[derive(Debug, Clone, PartialEq)]
pub struct Selection {
    /// The scores in [`crate::score()`]'s layout. A candidate that was not scored has validity
    /// [`crate::validity::LEVEL_NOT_SCORED`] (-1), NaN costs, boundary harm, risks, probabilities
    /// and harms, and `boundary_step` and `max_risk_step` -1. `best` is [`crate::score()`]'s best
    /// candidate.
    pub scores: RiskScores,
    /// (C,) whether each candidate was scored.
    pub scored: Vec<bool>,
    /// How much work the branch and bound did on the scored candidates.
    pub work: WorkCounts,
}

/// The best candidate of a scene and the scores of every candidate that could have been it, without
/// the risks of the others (module docs). Same validation and errors as [`crate::score()`].
///
/// # Example
/// ```
/// use ndarray::{Array2, Array3, Array4, Array5};
/// use riskcore::{score, select, AgentType, EgoParams, RiskConfig, Scene};
///
/// // 100 candidates at 0, 0.2, ..., 19.8 m/s, one car far to the side; the planner wants 10 m/s.
/// let t = 10;
/// let ego = Array3::from_shape_fn((100, t, 4), |(c, s, k)| {
///     let v = 0.2 * c as f64;
///     [v * 0.1 * (s + 1) as f64, 0.0, 0.0, v][k]
/// });
/// let means = Array4::from_shape_fn((1, 1, t, 2), |(_, _, _, k)| [0.0, 30.0][k]);
/// let covs = Array5::from_shape_fn((1, 1, t, 2, 2), |(_, _, _, a, b)| if a == b { 1.0 } else { 0.0 });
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
/// let config = RiskConfig { desired_speed: Some(10.0), w_speed: 1.0, ..RiskConfig::default() };
/// let chosen = select(&scene, &config, Some(1)).unwrap();
/// let all = score(&scene, &config, Some(1)).unwrap();
/// assert_eq!(chosen.scores.best, all.best);
/// assert_eq!(chosen.scores.cost[all.best], all.cost[all.best]);
/// // The first batch (the 32 candidates nearest 10 m/s) settles it: nothing else can cost less.
/// assert_eq!(chosen.scored.iter().filter(|&&s| s).count(), 32);
/// ```
pub fn select(
    scene: &Scene<'_>,
    config: &RiskConfig,
    num_threads: Option<usize>,
) -> Result<Selection, RiskError> {
    select_on(scene, config, num_threads, Isa::detected())
}

/// [`select`] on a chosen instruction set (capped at what the CPU has); the same bits on every
/// level. Not part of the API.
#[doc(hidden)]
pub fn select_on(
    scene: &Scene<'_>,
    config: &RiskConfig,
    num_threads: Option<usize>,
    isa: Isa,
) -> Result<Selection, RiskError> {
    with_call(scene, config, num_threads, false, isa, |call, pool| {
        let mut search = Search::new(call);
        // Phase 1: the speed bound of every candidate, and the search in its order.
        let bounds: Vec<f64> = pool.install(|| {
            (0..search.c)
                .into_par_iter()
                .with_min_len(BOUNDS_PER_TASK)
                .map(|i| speed_bound(call, i))
                .collect()
        });
        let order = ascending(&bounds, (0..search.c).collect());
        search.run(pool, &order, &bounds, true)?;
        // Phase 2, only when no candidate passed the risk-free checks (without a best, phase 1 ran
        // to its end, so every candidate's terms are known): the search among the highest
        // risk-free level, by planner terms.
        if search.best.is_none() && search.terms.iter().all(|t| t.level.is_some()) {
            let top = search.terms.iter().filter_map(|t| t.level).max();
            let closed = (0..search.c)
                .filter(|&i| search.terms[i].level == top)
                .collect();
            let planner: Vec<f64> = search.terms.iter().map(|t| t.planner).collect();
            let order = ascending(&planner, closed);
            search.run(pool, &order, &planner, false)?;
        }
        let (scores, work) = lay_out(
            call.dims.n_agents,
            search.results.iter().map(Option::as_ref),
        );
        Ok(Selection {
            scores,
            scored: search.results.iter().map(Option::is_some).collect(),
            work,
        })
    })
}

/// The state of [`select`]'s search.
struct Search<'c, 'a, 's> {
    call: &'c Call<'a, 's>,
    /// C.
    c: usize,
    /// Each candidate's [`CandidateTerms`], valid where `known`.
    terms: Vec<CandidateTerms>,
    known: Vec<bool>,
    /// The scored candidates' results.
    results: Vec<Option<CandidateResult>>,
    /// The best (cost, index) scored so far among the candidates that count (level 10 in phase
    /// 1, the closed level in phase 2).
    best: Option<(f64, usize)>,
}

impl<'c, 'a, 's> Search<'c, 'a, 's> {
    fn new(call: &'c Call<'a, 's>) -> Self {
        let c = call.dims.n_candidates;
        Search {
            call,
            c,
            terms: vec![CandidateTerms::UNKNOWN; c],
            known: vec![false; c],
            results: (0..c).map(|_| None).collect(),
            best: None,
        }
    }

    /// Go through `order` (ascending `bounds`, then index) in batches of the fixed schedule until
    /// the next (bound, index) cannot beat the best: the terms of each batch's candidates (where not
    /// known), then the risks of those that can still win: the candidates past the risk-free checks
    /// in phase 1 (`open`: the best counts level-10 candidates only), every candidate in phase 2 (all
    /// of `order` share one level).
    fn run(
        &mut self,
        pool: &rayon::ThreadPool,
        order: &[usize],
        bounds: &[f64],
        open: bool,
    ) -> Result<(), RiskError> {
        let call = self.call;
        let mut done = 0;
        while done < order.len() {
            let next = order[done];
            if self
                .best
                .is_some_and(|b| !may_beat((bounds[next], next), b))
            {
                break;
            }
            let size = FIRST_BATCH.max((done / 2).div_ceil(GROUP) * GROUP);
            let batch = &order[done..(done + size).min(order.len())];
            done += batch.len();
            let new: Vec<usize> = batch.iter().copied().filter(|&k| !self.known[k]).collect();
            let new_terms: Vec<CandidateTerms> = pool.install(|| {
                new.par_iter()
                    .with_min_len(TERMS_PER_TASK)
                    .map(|&i| candidate_terms(call, &ego_steps(call.scene, call.dims, i)))
                    .collect::<Result<Vec<_>, _>>()
            })?;
            for (&k, t) in new.iter().zip(new_terms) {
                self.terms[k] = t;
                self.known[k] = true;
            }
            let best = self.best;
            let terms = &self.terms;
            let to_score: Vec<usize> = batch
                .iter()
                .copied()
                .filter(|&k| {
                    (!open || terms[k].level.is_none())
                        && best.is_none_or(|b| may_beat((terms[k].planner, k), b))
                })
                .collect();
            let groups: Vec<Vec<CandidateResult>> = pool.install(|| {
                to_score
                    .par_chunks(GROUP)
                    .map_init(GroupScratch::default, |scratch, indices| {
                        score_group(call, scratch, indices, Some(terms))
                    })
                    .collect::<Result<Vec<_>, _>>()
            })?;
            for (&k, r) in to_score.iter().zip(groups.into_iter().flatten()) {
                let counts = !open || r.validity == LEVEL_VALID;
                if counts && self.best.is_none_or(|b| may_beat((r.cost, k), b)) {
                    self.best = Some((r.cost, k));
                }
                self.results[k] = Some(r);
            }
        }
        Ok(())
    }
}

/// Phase 1's bound of candidate `i`: the speed and jerk terms of its cost
/// ([`crate::costs::speed_terms`]), from the speeds its [`ego_steps`] carry (its speed column, or
/// [`derived_ego_speeds`]), without the ego steps' trigonometry or any geometry.
fn speed_bound(call: &Call<'_, '_>, i: usize) -> f64 {
    let (scene, dims) = (call.scene, call.dims);
    let t = dims.n_steps;
    let e = &scene.ego_states;
    if dims.ego_has_speed {
        speed_terms(t, |s| e[[i, s, 3]], scene.dt, call.config)
    } else {
        let v = derived_ego_speeds(scene, dims, i);
        speed_terms(t, |s| v[s], scene.dt, call.config)
    }
}

/// `indices` sorted by ascending `keys` (then index).
fn ascending(keys: &[f64], mut indices: Vec<usize>) -> Vec<usize> {
    indices.sort_by(|&a, &b| keys[a].total_cmp(&keys[b]).then(a.cmp(&b)));
    indices
}

/// Whether a candidate of cost (or cost bound) `cost` and index `index` can beat, or is, one of
/// cost `best.0` and index `best.1`: lower cost, or the same cost and a lower index (the tie rule
/// of [`crate::validity::best_candidate`]).
fn may_beat((cost, index): (f64, usize), best: (f64, usize)) -> bool {
    cost.total_cmp(&best.0).then(index.cmp(&best.1)).is_lt()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Regression guard for the tie rule: a bound equal to the best cost can still win on a lower
    /// index (its cost may equal the bound), and only then.
    #[test]
    fn may_beat_follows_the_lowest_index_tie_rule() {
        assert!(may_beat((1.5, 2), (1.5, 5)));
        assert!(!may_beat((1.5, 5), (1.5, 5)));
        assert!(!may_beat((1.5, 7), (1.5, 5)));
        assert!(may_beat((1.4, 9), (1.5, 5)));
        assert!(!may_beat((1.6, 0), (1.5, 5)));
    }

    /// Regression guard for the order of both phases: by key, ties by index.
    #[test]
    fn ascending_breaks_ties_by_index() {
        let keys = [3.0, 0.5, 1.0, 1.0, 0.1];
        assert_eq!(ascending(&keys, vec![0, 2, 3, 1]), vec![1, 2, 3, 0]);
        assert_eq!(ascending(&keys, (0..5).collect()), vec![4, 1, 2, 3, 0]);
    }
}

//! Choosing the best candidate without scoring every one: [`select`].
//!
//! A planner needs the best candidate of a cycle, not the risks of every candidate it rejects. The
//! total cost is J = w_risk L_risk + planner terms, with w_risk >= 0 and L_risk >= 0 (every ethical
//! cost is a non-negative combination of risks and harms; the config refuses negative weights), so
//! the planner terms alone are a lower bound of J, and they are cheap (no agent is involved). With
//! rounding to nearest, fl(a + b) >= b for a >= 0, so the bound holds for the computed costs too.
//!
//! [`select`] therefore computes every candidate's risk-free parts first (kinematics, the mean-agent
//! overlap, the road boundary, the planner terms: [`crate::score`]'s own functions), then the risks
//! of the candidates that can still be the best, in ascending order of their bound, and stops as
//! soon as the next bound exceeds the best cost found among candidates of the level that wins:
//!
//! - when some candidates pass the risk-free checks, the winner is among them (level 10 or 3, above
//!   0-2): a level-10 candidate found so far stops the search at the first bound above its cost (any
//!   later one costs more, or is level 3); without one every such candidate is scored;
//! - otherwise the winner is among the highest risk-free level present, and the same rule applies
//!   to its candidates.
//!
//! Ties follow [`crate::validity::best_candidate`] (lowest index): the order is (bound, index) and
//! the search stops only when (bound, index) > (best cost, best index). So `select` chooses exactly
//! the candidate [`crate::score`] chooses, and every candidate it scores has bit for bit the results
//! `score` gives it (the same functions on the same inputs; tests on random scenes, the workloads and
//! the recorded planning cycles). The candidates are scored in batches of a fixed schedule (the
//! first of [`FIRST_BATCH`], then half of what was scored so far, in whole groups of
//! [`crate::risk::GROUP`]), so which candidates are scored does not depend on the thread count either.
//!
//! Entry points: [`select`] and [`select_on`] (a chosen instruction set; not part of the API).

use rayon::prelude::*;

use crate::config::RiskConfig;
use crate::error::RiskError;
use crate::input::Scene;
use crate::isa::Isa;
use crate::risk::{GROUP, GroupScratch, WorkCounts, ego_steps};
use crate::score::{
    CandidateResult, CandidateTerms, RiskScores, candidate_terms, lay_out, score_group, with_call,
};
use crate::validity::LEVEL_VALID;

/// The first batch of candidates [`select`] scores: four groups of the side-by-side kernel, enough
/// for two threads to share.
pub const FIRST_BATCH: usize = 4 * GROUP;

/// Candidates per task of the risk-free pass (one rayon task is worth tens of microseconds).
const TERMS_PER_TASK: usize = 64;

/// The result of [`select`].
#[derive(Debug, Clone, PartialEq)]
pub struct Selection {
    /// The scores in [`crate::score`]'s layout. A candidate that was not scored has validity
    /// [`crate::validity::LEVEL_NOT_SCORED`] (-1), NaN costs, risks, probabilities and harms, and
    /// `max_risk_step` -1; its `boundary_harm` and `boundary_step` are computed (they need no risk).
    /// `best` is [`crate::score`]'s best candidate.
    pub scores: RiskScores,
    /// (C,) whether each candidate was scored.
    pub scored: Vec<bool>,
    /// How much work the branch and bound did on the scored candidates.
    pub work: WorkCounts,
}

/// The best candidate of a scene and the scores of every candidate that could have been it, without
/// the risks of the others (module docs). Same validation and errors as [`crate::score`].
///
/// # Example
/// ```
/// use ndarray::{Array2, Array3, Array4, Array5};
/// use riskcore::{score, select, AgentType, EgoParams, RiskConfig, Scene};
///
/// // 20 candidates at 0..19 m/s, one car far to the side; the planner wants 10 m/s.
/// let t = 10;
/// let ego = Array3::from_shape_fn((20, t, 4), |(c, s, k)| {
///     [c as f64 * 0.1 * (s + 1) as f64, 0.0, 0.0, c as f64][k]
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
/// let config = RiskConfig { desired_speed: Some(10.0), ..RiskConfig::default() };
/// let chosen = select(&scene, &config, Some(1)).unwrap();
/// let all = score(&scene, &config, Some(1)).unwrap();
/// assert_eq!(chosen.scores.best, all.best);
/// assert_eq!(chosen.scores.cost[all.best], all.cost[all.best]);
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
        let c = call.dims.n_candidates;
        let terms: Vec<CandidateTerms> = pool.install(|| {
            (0..c)
                .into_par_iter()
                .with_min_len(TERMS_PER_TASK)
                .map(|i| candidate_terms(call, &ego_steps(call.scene, call.dims, i)))
                .collect::<Result<Vec<_>, _>>()
        })?;
        let (order, stop_level) = search_order(&terms);
        let mut results: Vec<Option<CandidateResult>> = (0..c).map(|_| None).collect();
        // The best (cost, index) scored so far among the candidates of `stop_level` (any level
        // when `None`).
        let mut best: Option<(f64, usize)> = None;
        let mut done = 0;
        while done < order.len() {
            let next = order[done];
            if best.is_some_and(|b| !may_beat((terms[next].planner, next), b)) {
                break;
            }
            let size = FIRST_BATCH.max((done / 2).div_ceil(GROUP) * GROUP);
            let batch = &order[done..(done + size).min(order.len())];
            let groups: Vec<Vec<CandidateResult>> = pool.install(|| {
                batch
                    .par_chunks(GROUP)
                    .map_init(GroupScratch::default, |scratch, indices| {
                        score_group(call, scratch, indices, Some(&terms))
                    })
                    .collect::<Result<Vec<_>, _>>()
            })?;
            for (&k, r) in batch.iter().zip(groups.into_iter().flatten()) {
                let counts = stop_level.is_none_or(|level| r.validity == level);
                if counts && best.is_none_or(|b| may_beat((r.cost, k), b)) {
                    best = Some((r.cost, k));
                }
                results[k] = Some(r);
            }
            done += batch.len();
        }
        let (scores, work) = lay_out(
            call.dims.n_agents,
            results.iter().map(Option::as_ref),
            &terms,
        );
        Ok(Selection {
            scores,
            scored: results.iter().map(Option::is_some).collect(),
            work,
        })
    })
}

/// Whether a candidate of cost (or cost bound) `cost` and index `index` can beat, or is, one of
/// cost `best.0` and index `best.1`: lower cost, or the same cost and a lower index (the tie rule
/// of [`crate::validity::best_candidate`]).
fn may_beat((cost, index): (f64, usize), best: (f64, usize)) -> bool {
    cost.total_cmp(&best.0).then(index.cmp(&best.1)).is_lt()
}

/// The candidates that can be the best, in the order [`select`] scores them (ascending planner
/// terms, then index), and the level whose best cost stops the search: [`LEVEL_VALID`] when some
/// candidates pass the risk-free checks (the search is among them), `None` when none does (the
/// search is among the highest risk-free level present, whose candidates all share that level).
fn search_order(terms: &[CandidateTerms]) -> (Vec<usize>, Option<i32>) {
    let open: Vec<usize> = (0..terms.len())
        .filter(|&i| terms[i].level.is_none())
        .collect();
    let (mut order, stop_level) = if open.is_empty() {
        let top = terms.iter().filter_map(|t| t.level).max();
        let order = (0..terms.len())
            .filter(|&i| terms[i].level == top)
            .collect();
        (order, None)
    } else {
        (open, Some(LEVEL_VALID))
    };
    order.sort_by(|&a, &b| {
        terms[a]
            .planner
            .total_cmp(&terms[b].planner)
            .then(a.cmp(&b))
    });
    (order, stop_level)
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

    fn terms(planner: f64, level: Option<i32>) -> CandidateTerms {
        CandidateTerms {
            planner,
            r_b: 0.0,
            k_b: -1,
            level,
        }
    }

    /// The search is among the candidates passing the risk-free checks when there are any (stopped
    /// by a level-10 cost), else among the highest risk-free level; by bound, then index.
    #[test]
    fn search_order_picks_the_winning_levels() {
        let t = [
            terms(3.0, None),
            terms(0.5, Some(2)),
            terms(1.0, None),
            terms(1.0, None),
            terms(0.1, Some(0)),
        ];
        assert_eq!(search_order(&t), (vec![2, 3, 0], Some(LEVEL_VALID)));
        let closed = [
            terms(3.0, Some(1)),
            terms(0.5, Some(0)),
            terms(2.0, Some(1)),
        ];
        assert_eq!(search_order(&closed), (vec![2, 0], None));
    }
}

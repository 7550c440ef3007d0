//! Backtrack sampler against the reference definition, computed here
//! literally from each transition's own distance (no groups).

use std::collections::HashMap;

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

use super::*;
use crate::replay::stats::{chi_square_ok, Tally};
use crate::replay::storage::tests::step;
use crate::replay::TdPriority;

fn replay(capacity: usize, config: BacktrackConfig) -> BacktrackReplay {
    BacktrackReplay::new(capacity, 2, ActionSpec::Discrete, config, None).unwrap()
}

fn replay_per(
    capacity: usize,
    config: BacktrackConfig,
    per: Option<TdPriority>,
) -> BacktrackReplay {
    BacktrackReplay::new(capacity, 2, ActionSpec::Discrete, config, per).unwrap()
}

fn config(h0: f64, rho: f64, lambda_trunc: f64) -> BacktrackConfig {
    BacktrackConfig {
        h0,
        h_max: Some(h0),
        rho,
        lambda_trunc,
        ..Default::default()
    }
}

/// Pushes one whole episode for `actor`; returns its ids.
fn episode(r: &mut BacktrackReplay, actor: usize, len: usize, kind: EndKind) -> Vec<u64> {
    (0..len)
        .map(|t| {
            let last = t + 1 == len;
            let s = step(
                actor,
                t,
                last && kind == EndKind::Terminated,
                last && kind == EndKind::Truncated,
            );
            r.push(actor, &s).unwrap()
        })
        .collect()
}

fn running(r: &mut BacktrackReplay, actor: usize, len: usize) -> Vec<u64> {
    (0..len)
        .map(|t| r.push(actor, &step(actor, t, false, false)).unwrap())
        .collect()
}

fn ended(distance: u32, kind: EndKind) -> Option<EpisodeState> {
    Some(EpisodeState::Ended { distance, kind })
}

/// Every stored id is in its `expected` state, or running if not listed.
fn assert_states(r: &BacktrackReplay, expected: &HashMap<u64, Option<EpisodeState>>) {
    for id in r.storage.stored_ids() {
        let want = expected
            .get(&id)
            .copied()
            .unwrap_or(Some(EpisodeState::Running));
        assert_eq!(r.episode_state(id), want, "id {id}");
    }
}

/// The reference's P(i) over the stored ids, from exact distances:
/// `(1 - rho) w_i q_i / sum_j w_j q_j + rho / N`, uniform if `sum w q = 0`.
fn definition(r: &BacktrackReplay, progress: Progress) -> HashMap<u64, f64> {
    let c = &r.config;
    let h = r.horizon(progress);
    let ids: Vec<u64> = r.storage.stored_ids().collect();
    let n = ids.len() as f64;
    let wq: Vec<f64> = ids
        .iter()
        .map(|&id| {
            let q = r.groups.priority_of(r.storage.slot_of(id).unwrap());
            match r.episode_state(id).unwrap() {
                EpisodeState::Running => 0.0,
                EpisodeState::Ended { distance, kind } => {
                    let scale = if kind == EndKind::Truncated {
                        c.lambda_trunc
                    } else {
                        1.0
                    };
                    scale * (-(distance as f64) / h).exp() * q
                }
            }
        })
        .collect();
    let total: f64 = wq.iter().sum();
    ids.iter()
        .zip(&wq)
        .map(|(&id, &x)| {
            let p = if total > 0.0 {
                (1.0 - c.rho) * x / total + c.rho / n
            } else {
                1.0 / n
            };
            (id, p)
        })
        .collect()
}

/// Draws `rounds` batches of 64; tallies ids (as offsets from the oldest).
fn tally(r: &mut BacktrackReplay, progress: Progress, rounds: u64, seed: u64) -> (Tally, Batch) {
    let mut rng = Pcg64::seed_from_u64(seed);
    let first = r.storage.stored_ids().start;
    let mut t = Tally::new(r.len());
    let mut batch = Batch::new(2, ActionSpec::Discrete);
    for _ in 0..rounds {
        r.sample_into(64, &mut rng, progress, &mut batch).unwrap();
        batch
            .indices
            .iter()
            .for_each(|&id| t.add((id - first) as usize));
    }
    (t, batch)
}

fn probs_by_offset(r: &BacktrackReplay, p: &HashMap<u64, f64>) -> Vec<f64> {
    r.storage.stored_ids().map(|id| p[&id]).collect()
}

#[test]
fn distances_walk_back_when_an_episode_ends() {
    let mut r = replay(32, BacktrackConfig::default());
    let ids = running(&mut r, 0, 4);
    assert!(ids
        .iter()
        .all(|&id| r.episode_state(id) == Some(EpisodeState::Running)));
    let last = r.push(0, &step(0, 4, true, false)).unwrap();
    for (k, &id) in ids.iter().chain([&last]).enumerate() {
        assert_eq!(
            r.episode_state(id),
            ended(4 - k as u32, EndKind::Terminated)
        );
    }
    let ids = episode(&mut r, 0, 3, EndKind::Truncated);
    for (k, &id) in ids.iter().enumerate() {
        assert_eq!(r.episode_state(id), ended(2 - k as u32, EndKind::Truncated));
    }
    // Both flags: termination wins.
    let id = r.push(0, &step(0, 0, true, true)).unwrap();
    assert_eq!(r.episode_state(id), ended(0, EndKind::Terminated));
    assert_eq!(r.longest_episode(), 5);
    r.groups.check(r.len());
}

/// An episode cut short by a lost server ends where its stored steps end,
/// as a truncated one; the other actor's episode runs on.
#[test]
fn truncate_ends_a_running_episode_as_truncated() {
    let mut r = replay(32, BacktrackConfig::default());
    let cut = running(&mut r, 0, 3);
    let other = running(&mut r, 1, 2);
    r.truncate(0);
    for (k, &id) in cut.iter().enumerate() {
        assert_eq!(r.episode_state(id), ended(2 - k as u32, EndKind::Truncated));
    }
    for &id in &other {
        assert_eq!(r.episode_state(id), Some(EpisodeState::Running));
    }
    r.truncate(0);
    let next = running(&mut r, 0, 1);
    assert_eq!(r.episode_state(next[0]), Some(EpisodeState::Running));
    assert_eq!(r.longest_episode(), 3);
    r.groups.check(r.len());
}

#[test]
fn interleaved_actors_get_distances_of_their_own_episodes() {
    let mut r = replay(10_000, BacktrackConfig::default());
    let mut rng = Pcg64::seed_from_u64(7);
    let k = 4;
    // Actor a's episodes have lengths 3 + a + 5 * (episode index % 3).
    let mut current: Vec<Vec<u64>> = vec![Vec::new(); k];
    let mut episodes_done = vec![0usize; k];
    let mut expected = HashMap::new();
    for _ in 0..3000 {
        let a = rng.random_range(0..k);
        let len = 3 + a + 5 * (episodes_done[a] % 3);
        let t = current[a].len();
        let last = t + 1 == len;
        let kind = if episodes_done[a] % 2 == 0 {
            EndKind::Terminated
        } else {
            EndKind::Truncated
        };
        let s = step(
            a,
            t,
            last && kind == EndKind::Terminated,
            last && kind == EndKind::Truncated,
        );
        current[a].push(r.push(a, &s).unwrap());
        if last {
            for (i, id) in current[a].drain(..).enumerate() {
                expected.insert(id, ended((len - 1 - i) as u32, kind));
            }
            episodes_done[a] += 1;
        }
    }
    assert_states(&r, &expected);
    assert!(episodes_done.iter().all(|&e| e > 50));
    r.groups.check(r.len());
}

#[test]
fn distances_after_eviction() {
    let mut r = replay(6, BacktrackConfig::default());
    let a = episode(&mut r, 0, 4, EndKind::Terminated);
    let b = running(&mut r, 1, 4);
    // a[0], a[1] are gone; the rest keep the distances they got at the end.
    assert_eq!(r.episode_state(a[0]), None);
    assert_eq!(r.episode_state(a[1]), None);
    assert_eq!(r.episode_state(a[2]), ended(1, EndKind::Terminated));
    assert_eq!(r.episode_state(a[3]), ended(0, EndKind::Terminated));
    r.groups.check(6);
    // b runs past the capacity: its own oldest steps go while it runs.
    let mut b_rest = running(&mut r, 1, 2);
    b_rest.push(r.push(1, &step(1, 6, false, true)).unwrap());
    assert!(a
        .iter()
        .chain(&b[..1])
        .all(|&id| r.episode_state(id).is_none()));
    let survivors: Vec<u64> = b[1..].iter().chain(&b_rest).copied().collect();
    assert_eq!(survivors.len(), 6);
    for (k, &id) in survivors.iter().enumerate() {
        // Step t = k + 1 of an episode whose last step is 6.
        assert_eq!(r.episode_state(id), ended(5 - k as u32, EndKind::Truncated));
    }
    assert_eq!(r.longest_episode(), 7);
    r.groups.check(6);
}

/// A random model check: several actors, random episode lengths (some
/// longer than the buffer), eviction throughout, BT + PER updates mixed in.
#[test]
fn model_check_under_eviction() {
    for per in [None, Some(TdPriority::default())] {
        let mut r = replay_per(50, BacktrackConfig::default(), per);
        let mut rng = Pcg64::seed_from_u64(17);
        let mut current: Vec<Vec<u64>> = vec![Vec::new(); 3];
        let mut expected = HashMap::new();
        for i in 0..5000 {
            let a = rng.random_range(0..3);
            let t = current[a].len();
            let end = rng.random_bool(if t > 60 { 1.0 } else { 0.05 });
            let truncated = end && rng.random_bool(0.5);
            current[a].push(
                r.push(a, &step(a, t, end && !truncated, truncated))
                    .unwrap(),
            );
            if end {
                let kind = if truncated {
                    EndKind::Truncated
                } else {
                    EndKind::Terminated
                };
                let len = current[a].len();
                for (k, id) in current[a].drain(..).enumerate() {
                    expected.insert(id, ended((len - 1 - k) as u32, kind));
                }
            }
            if i % 7 == 0 {
                let b = r.sample(8, &mut rng, Progress::new(i, 5000)).unwrap();
                let td: Vec<f32> = b
                    .indices
                    .iter()
                    .map(|_| rng.random::<f32>() * 3.0)
                    .collect();
                r.update_priorities(&b.indices, &td).unwrap();
            }
            if i % 50 == 0 {
                r.groups.check(r.len());
                assert_states(&r, &expected);
            }
        }
    }
}

#[test]
fn running_episodes_weigh_zero_but_stay_reachable_through_rho() {
    let mut r = replay(100, config(2.0, 0.3, 0.5));
    episode(&mut r, 0, 4, EndKind::Terminated);
    let run = running(&mut r, 1, 3);
    let progress = Progress::new(0, 10);
    for &id in &run {
        assert!((r.probability(id, progress).unwrap() - 0.3 / 7.0).abs() < 1e-15);
    }
    let p = definition(&r, progress);
    let (t, _) = tally(&mut r, progress, 3000, 1);
    chi_square_ok(&t.counts, &probs_by_offset(&r, &p), 3000 * 64);

    // Without the uniform share they are never drawn, and the IS weights
    // stay finite: the max is over what can be drawn.
    let mut r = replay(100, config(2.0, 0.0, 0.5));
    episode(&mut r, 0, 4, EndKind::Terminated);
    running(&mut r, 1, 3);
    let (t, batch) = tally(&mut r, progress, 300, 2);
    assert!(t.counts[4..].iter().all(|&c| c == 0));
    assert!(batch
        .weights
        .iter()
        .all(|w| w.is_finite() && *w > 0.0 && *w <= 1.0));
}

#[test]
fn no_positive_weight_means_uniform() {
    let mut r = replay(100, config(2.0, 0.1, 0.0));
    running(&mut r, 0, 5);
    episode(&mut r, 1, 3, EndKind::Truncated); // lambda_trunc = 0
    let progress = Progress::new(0, 1);
    assert!(r
        .storage
        .stored_ids()
        .all(|id| r.probability(id, progress) == Some(1.0 / 8.0)));
    let (t, batch) = tally(&mut r, progress, 1000, 3);
    chi_square_ok(&t.counts, &[1.0 / 8.0; 8], 1000 * 64);
    assert!(batch.weights.iter().all(|&w| w == 1.0));
}

/// Empirical frequencies against the definition's P(i), all distances exact
/// (< 64): chi-square at significance 1e-6, at three points of training.
#[test]
fn frequencies_match_the_definition() {
    let cfg = BacktrackConfig {
        h0: 1.5,
        h_max: None,
        kappa: 0.5,
        rho: 0.15,
        lambda_trunc: 0.4,
        ..Default::default()
    };
    let mut r = replay(120, cfg);
    for (i, len) in [9, 30, 4, 17, 25, 1, 40, 12].into_iter().enumerate() {
        let kind = if i % 3 == 2 {
            EndKind::Truncated
        } else {
            EndKind::Terminated
        };
        episode(&mut r, i % 2, len, kind);
    }
    running(&mut r, 2, 6);
    assert_eq!(r.len(), 120); // 144 pushed: eviction is in play.
    for (seed, progress) in [(0, 0), (30, 100), (100, 100)].into_iter().enumerate() {
        let progress = Progress::new(progress.0, progress.1);
        let p = definition(&r, progress);
        for (&id, &pi) in &p {
            assert!(
                (r.probability(id, progress).unwrap() - pi).abs() < 1e-12,
                "id {id}"
            );
        }
        let (t, _) = tally(&mut r, progress, 3000, 10 + seed as u64);
        chi_square_ok(&t.counts, &probs_by_offset(&r, &p), 3000 * 64);
    }
}

/// Long episodes (up to 1500 steps, both end kinds) for the bucketing tests.
fn long_episodes(buckets_per_octave: u32) -> BacktrackReplay {
    let mut r = replay(
        4000,
        BacktrackConfig {
            rho: 0.1,
            buckets_per_octave,
            ..Default::default()
        },
    );
    for (i, len) in [900, 40, 1500, 300, 700, 150].into_iter().enumerate() {
        episode(
            &mut r,
            0,
            len,
            if i % 2 == 0 {
                EndKind::Terminated
            } else {
                EndKind::Truncated
            },
        );
    }
    r
}

/// Beyond 64 steps distances share log buckets whose members all weigh
/// `exp(-mean d / h)`. Against the exact definition the total variation
/// distance is measured at about 0.06 / S and the worst per-transition
/// relative error at about 1.3-1.5 / S (S buckets per octave, h from 2 to 1500;
/// S = 16: 0.37% and 7.8%). Bounds asserted: TV < 0.08 / S, relative < 1.6 / S;
/// below 64 steps the sampler is exact (h = 2: TV < 1e-12).
#[test]
fn bucketing_error_against_the_exact_distribution() {
    for s in [4u32, 8, 16, 32] {
        let mut r = long_episodes(s);
        for h in [2.0, 16.0, 64.0, 100.0, 256.0, 1500.0] {
            r.config.h0 = h;
            r.config.h_max = Some(h);
            let progress = Progress::new(0, 1);
            let exact = definition(&r, progress);
            let (mut tv, mut worst) = (0.0, 0.0f64);
            for (&id, &pe) in &exact {
                let ps = r.probability(id, progress).unwrap();
                tv += 0.5 * (ps - pe).abs();
                worst = worst.max((ps / pe - 1.0).abs());
            }
            println!(
                "S = {s}, h = {h}: {} groups, TV {tv:.2e}, worst relative {worst:.3}",
                r.group_count()
            );
            assert!(
                tv < 0.08 / s as f64,
                "S = {s}, h = {h}: total variation {tv}"
            );
            assert!(
                worst < 1.6 / s as f64,
                "S = {s}, h = {h}: relative error {worst}"
            );
            if h == 2.0 {
                assert!(tv < 1e-12);
            }
        }
    }
}

/// Where buckets are in play, the draws follow the sampler's own P
/// (chi-square, 1e-6), which is also what the IS weights use.
#[test]
fn bucketed_draws_follow_the_sampler_probabilities() {
    let mut r = long_episodes(BacktrackConfig::default().buckets_per_octave);
    r.config.h0 = 100.0;
    r.config.h_max = Some(100.0);
    let progress = Progress::new(0, 1);
    let p: HashMap<u64, f64> = r
        .storage
        .stored_ids()
        .map(|id| (id, r.probability(id, progress).unwrap()))
        .collect();
    let (t, batch) = tally(&mut r, progress, 3000, 4);
    chi_square_ok(&t.counts, &probs_by_offset(&r, &p), 3000 * 64);
    let p_min = p.values().copied().fold(f64::INFINITY, f64::min);
    for (&id, &w) in batch.indices.iter().zip(&batch.weights) {
        let want = (p[&id] / p_min).powf(-progress.beta(r.config.beta0));
        assert!((w as f64 - want).abs() < 1e-6);
    }
}

/// The literal formulas on six transitions, h = 2, beta = 0.75.
#[test]
fn is_weights_exact_on_a_small_example() {
    let cfg = BacktrackConfig {
        h0: 1.0,
        h_max: Some(3.0),
        kappa: 1.0,
        rho: 0.25,
        lambda_trunc: 0.5,
        beta0: 0.5,
        ..Default::default()
    };
    let mut r = replay(10, cfg);
    episode(&mut r, 0, 3, EndKind::Terminated); // ids 0..3: d = 2, 1, 0
    episode(&mut r, 1, 2, EndKind::Truncated); // ids 3, 4: d = 1, 0
    running(&mut r, 2, 1); // id 5
    let progress = Progress::new(5, 10);
    assert_eq!(r.horizon(progress), 2.0);
    let e = |x: f64| x.exp();
    let w = [e(-1.0), e(-0.5), 1.0, 0.5 * e(-0.5), 0.5, 0.0];
    let sum: f64 = w.iter().sum();
    let p: Vec<f64> = w.iter().map(|wi| 0.75 * wi / sum + 0.25 / 6.0).collect();
    let u: Vec<f64> = p.iter().map(|pi| (6.0 * pi).powf(-0.75)).collect();
    let u_max = u.iter().copied().fold(0.0, f64::max);
    for id in 0..6 {
        assert!((r.probability(id, progress).unwrap() - p[id as usize]).abs() < 1e-15);
    }
    let mut rng = Pcg64::seed_from_u64(8);
    let b = r.sample(256, &mut rng, progress).unwrap();
    let mut seen = [false; 6];
    for (&id, &wt) in b.indices.iter().zip(&b.weights) {
        let want = u[id as usize] / u_max;
        assert!((wt as f64 - want).abs() < 1e-6, "id {id}: {wt} vs {want}");
        seen[id as usize] = true;
    }
    assert!(seen.iter().all(|&s| s));
    assert_eq!(
        b.weights[b.indices.iter().position(|&i| i == 5).unwrap()],
        1.0
    );
}

#[test]
fn truncated_episodes_scale_by_lambda() {
    for lambda in [0.0, 0.3, 1.0] {
        let mut r = replay(100, config(3.0, 0.0, lambda));
        let term = episode(&mut r, 0, 5, EndKind::Terminated);
        let trunc = episode(&mut r, 1, 5, EndKind::Truncated);
        let progress = Progress::new(0, 1);
        for (&a, &b) in term.iter().zip(&trunc) {
            let (pa, pb) = (
                r.probability(a, progress).unwrap(),
                r.probability(b, progress).unwrap(),
            );
            assert!(
                (pb - lambda * pa).abs() < 1e-15,
                "lambda {lambda}: {pb} vs {pa}"
            );
        }
        let p = definition(&r, progress);
        let (t, _) = tally(&mut r, progress, 1000, 5);
        if lambda == 0.0 {
            assert!(t.counts[5..].iter().all(|&c| c == 0));
        }
        chi_square_ok(&t.counts, &probs_by_offset(&r, &p), 1000 * 64);
    }
}

#[test]
fn horizon_follows_the_curriculum() {
    let cfg = BacktrackConfig {
        h0: 2.0,
        h_max: None,
        kappa: 0.5,
        ..Default::default()
    };
    let mut r = replay(100, cfg.clone());
    assert_eq!(r.horizon(Progress::new(50, 100)), 2.0); // nothing ended: h0
    episode(&mut r, 0, 12, EndKind::Truncated);
    episode(&mut r, 1, 7, EndKind::Terminated);
    assert_eq!(r.horizon(Progress::new(0, 100)), 2.0);
    assert_eq!(r.horizon(Progress::new(25, 100)), 7.0);
    assert_eq!(r.horizon(Progress::new(50, 100)), 12.0);
    assert_eq!(r.horizon(Progress::new(90, 100)), 12.0);
    let fixed = BacktrackConfig {
        h_max: Some(42.0),
        kappa: 0.0,
        ..cfg
    };
    assert_eq!(fixed.horizon(Progress::new(0, 100), 12), 42.0);
    for bad in [
        BacktrackConfig {
            rho: 1.5,
            ..Default::default()
        },
        BacktrackConfig {
            h0: 0.0,
            ..Default::default()
        },
    ] {
        assert!(BacktrackReplay::new(4, 2, ActionSpec::Discrete, bad, None).is_err());
    }
}

/// BT + PER: P(i) = (1 - rho) w_i q_i / sum w q + rho / N, checked literally,
/// by frequency (chi-square, 1e-6) and through the IS weights.
#[test]
fn bt_per_matches_its_definition() {
    let per = TdPriority {
        alpha: 0.7,
        epsilon: 0.01,
    };
    let mut r = replay_per(
        200,
        BacktrackConfig {
            h0: 4.0,
            h_max: Some(4.0),
            rho: 0.2,
            ..Default::default()
        },
        Some(per),
    );
    for (i, len) in [20, 8, 35, 12].into_iter().enumerate() {
        episode(
            &mut r,
            i % 2,
            len,
            if i == 1 {
                EndKind::Truncated
            } else {
                EndKind::Terminated
            },
        );
    }
    let run = running(&mut r, 3, 5);
    let ids: Vec<u64> = r.storage.stored_ids().collect();
    let td: Vec<f32> = ids
        .iter()
        .map(|&id| ((id * 13) % 17) as f32 * 0.25)
        .collect();
    r.update_priorities(&ids, &td).unwrap();
    let progress = Progress::new(1, 4);
    let p = definition(&r, progress);
    for (&id, &pi) in &p {
        assert!((r.probability(id, progress).unwrap() - pi).abs() < 1e-12);
    }
    // A zero TD error still leaves q = epsilon^alpha.
    let zero = ids.iter().position(|&id| (id * 13) % 17 == 0).unwrap();
    assert!(
        (r.groups.priority_of(r.storage.slot_of(ids[zero]).unwrap()) - 0.01f64.powf(0.7)).abs()
            < 1e-12
    );
    let beta = progress.beta(r.config.beta0);
    let p_min = p.values().copied().fold(f64::INFINITY, f64::min);
    let first = ids[0];
    let (t, batch) = tally(&mut r, progress, 3000, 6);
    chi_square_ok(&t.counts, &probs_by_offset(&r, &p), 3000 * 64);
    for (&id, &w) in batch.indices.iter().zip(&batch.weights) {
        let want = (p[&id] / p_min).powf(-beta);
        assert!((w as f64 - want).abs() < 1e-6 * want.max(1e-3), "id {id}");
    }
    assert!(t.counts[(run[0] - first) as usize..].iter().all(|&c| c > 0));

    // A running transition's priority survives its episode's end, and new
    // transitions enter at the largest priority seen (|9.0| + 0.01).
    r.update_priorities(&[run[0]], &[9.0]).unwrap();
    let last = r.push(3, &step(3, 5, true, false)).unwrap();
    let q = |r: &BacktrackReplay, id| r.groups.priority_of(r.storage.slot_of(id).unwrap());
    assert_eq!(r.episode_state(run[0]), ended(5, EndKind::Terminated));
    assert!((q(&r, run[0]) - 9.01f64.powf(0.7)).abs() < 1e-12);
    assert!((q(&r, last) - 9.01f64.powf(0.7)).abs() < 1e-12);
    r.groups.check(r.len());
}

/// A resumed run's envs restart: the episodes running at the checkpoint
/// end where they stand, as truncations, and the actors start anew.
#[test]
fn cut_episodes_end_the_running_ones_as_truncations() {
    let mut r = replay(16, config(10.0, 0.0, 0.5));
    for t in 0..3 {
        r.push(0, &step(0, t, false, false)).unwrap();
    }
    r.push(1, &step(1, 0, true, false)).unwrap();
    r.cut_episodes();
    let ended = |distance| {
        Some(EpisodeState::Ended {
            distance,
            kind: EndKind::Truncated,
        })
    };
    assert_eq!(
        [0, 1, 2].map(|id| r.episode_state(id)),
        [ended(2), ended(1), ended(0)]
    );
    assert_eq!(
        r.episode_state(3),
        Some(EpisodeState::Ended {
            distance: 0,
            kind: EndKind::Terminated
        })
    );
    let id = r.push(0, &step(0, 0, true, false)).unwrap();
    assert_eq!(
        r.episode_state(id),
        Some(EpisodeState::Ended {
            distance: 0,
            kind: EndKind::Terminated
        })
    );
    assert_eq!(
        r.episode_state(0),
        ended(2),
        "the cut episode is not extended"
    );
    r.groups.check(5);
}

/// `success_only`: an episode that terminates on its best reward backtracks;
/// one that ends lower (a fall) or truncates stays weighted as running.
#[test]
fn success_only_backtracks_successes_alone() {
    let cfg = BacktrackConfig {
        success_only: true,
        ..config(2.0, 0.2, 0.5)
    };
    let mut r = replay(64, cfg);
    let success = episode(&mut r, 0, 4, EndKind::Terminated); // rewards 0, 1, 2, 3
    let truncated = episode(&mut r, 1, 4, EndKind::Truncated);
    let fall: Vec<u64> = (0..4)
        .map(|t| {
            let mut s = step(2, t, t == 3, false);
            s.reward = if t == 3 { -10.0 } else { 1.0 };
            r.push(2, &s).unwrap()
        })
        .collect();
    let mut expected = HashMap::new();
    for (k, &id) in success.iter().enumerate() {
        expected.insert(id, ended(3 - k as u32, EndKind::Terminated));
    }
    assert_states(&r, &expected);
    let progress = Progress::new(0, 10);
    for id in truncated.into_iter().chain(fall) {
        assert_eq!(r.probability(id, progress), Some(0.2 / 12.0));
    }
}

/// `is_norm = "batch_mean"`: the same draws as the default, the weights
/// rescaled to average 1.
#[test]
fn batch_mean_weights_average_one() {
    let fill = |cfg: BacktrackConfig| {
        let mut r = replay(64, cfg);
        episode(&mut r, 0, 9, EndKind::Terminated);
        running(&mut r, 1, 5);
        r
    };
    let mut by_max = fill(config(2.0, 0.2, 0.5));
    let mut by_mean = fill(BacktrackConfig {
        is_norm: IsNorm::BatchMean,
        ..config(2.0, 0.2, 0.5)
    });
    let (_, a) = tally(&mut by_max, Progress::new(3, 10), 1, 4);
    let (_, b) = tally(&mut by_mean, Progress::new(3, 10), 1, 4);
    assert_eq!(a.indices, b.indices);
    let mean = a.weights.iter().map(|&w| f64::from(w)).sum::<f64>() / 64.0;
    assert!(a.weights.iter().any(|&w| w < 1.0));
    for (wa, wb) in a.weights.iter().zip(&b.weights) {
        assert!((f64::from(*wa) / mean - f64::from(*wb)).abs() < 1e-6);
    }
    let mean_b = b.weights.iter().map(|&w| f64::from(w)).sum::<f64>() / 64.0;
    assert!((mean_b - 1.0).abs() < 1e-6);
}

/// `horizon_by = "td_error"`: the horizon stays at h0 whatever the step
/// count and moves to h_max as the TD error falls from its first batch's.
#[test]
fn the_td_clock_moves_the_horizon() {
    let cfg = BacktrackConfig {
        h_max: Some(10.0),
        horizon_by: HorizonBy::TdError,
        ..config(2.0, 0.2, 0.5)
    };
    let mut r = replay(64, cfg);
    let ids = episode(&mut r, 0, 4, EndKind::Terminated);
    assert_eq!(r.horizon(Progress::new(100, 100)), 2.0);
    r.update_priorities(&ids, &[4.0; 4]).unwrap();
    assert_eq!(r.horizon(Progress::new(100, 100)), 2.0);
    for _ in 0..3000 {
        r.update_priorities(&ids, &[-1.0; 4]).unwrap();
    }
    // 1 - 1/4 of the way: 2 + 8 * 0.75.
    assert!((r.horizon(Progress::new(0, 100)) - 8.0).abs() < 1e-6);
    assert!(r.update_priorities(&ids, &[1.0; 3]).is_err());
}

/// `sweep`: each ended episode is drawn once, from its last step back, then
/// draws fall back to uniform; evicted transitions are skipped.
#[test]
fn the_sweep_replays_each_episode_backwards_once() {
    let cfg = BacktrackConfig {
        sweep: true,
        ..config(2.0, 0.0, 0.5)
    };
    let mut r = replay(8, cfg);
    let mut rng = Pcg64::seed_from_u64(7);
    let mut batch = Batch::new(2, ActionSpec::Discrete);
    let first = episode(&mut r, 0, 3, EndKind::Terminated);
    running(&mut r, 1, 2);
    let second = episode(&mut r, 0, 2, EndKind::Truncated);
    r.sample_into(4, &mut rng, Progress::new(0, 1), &mut batch)
        .unwrap();
    assert_eq!(batch.indices, [first[2], first[1], first[0], second[1]]);
    assert!(batch.weights.iter().all(|&w| w == 1.0));
    r.sample_into(1, &mut rng, Progress::new(0, 1), &mut batch)
        .unwrap();
    assert_eq!(batch.indices, [second[0]]);
    // The queue is empty: uniform draws over the 7 stored.
    let (t, _) = tally(&mut r, Progress::new(0, 1), 500, 8);
    chi_square_ok(&t.counts, &[1.0 / 7.0; 7], 500 * 64);

    // Queued transitions evicted before their turn are skipped.
    let late = episode(&mut r, 0, 3, EndKind::Terminated);
    running(&mut r, 1, 6);
    assert_eq!(r.storage.slot_of(late[0]), None);
    r.sample_into(3, &mut rng, Progress::new(0, 1), &mut batch)
        .unwrap();
    assert_eq!(batch.indices[..2], [late[2], late[1]]);
}

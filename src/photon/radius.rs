//! Photon radii for the beam radiance estimate (Jarosz et al. 2008, section 4, step 3): each
//! photon becomes a disc whose radius adapts to the local photon density.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use rayon::prelude::*;

use super::kdtree::{KdTree, KthScratch};
use crate::math::{cbrt, Vec3};
use crate::memory::{try_filled, AllocError};
use crate::scene::RadiusRule;

/// Queries per rayon task: consecutive tree slots are spatially close (pre-order subtrees are
/// contiguous), so a task's queries share cache lines of the tree.
const CHUNK: usize = 256;

/// The adaptive radius of every photon, in tree order (`radii[i]` belongs to
/// `tree.points()[i]`).
///
/// With `m = n - 1` other photons and `d_j(i)` the distance from photon `i` to its `j`-th
/// nearest *other* photon (the photon itself is not counted; ties are broken by slot):
/// - `m >= k`: `r_i = d_k(i)`;
/// - `0 < m < k`: `r_i = d_m(i) * (k / m)^(1/3)`, the ball that would hold `k` photons if the
///   density of the `m` (`m` photons in a ball of radius `d_m`) extended further — a 3D
///   density's count grows as `r^3`;
/// - `m = 0`: `r_i = fallback_radius`;
///
/// and finally `r_i = max(r_i, min_radius)`, so coincident photons never get a zero radius.
///
/// Consistency: for a photon density `rho(x)` (photons per unit volume, proportional to `n`),
/// the expected number of photons in the ball of radius `r` is `rho (4/3) pi r^3`, so
/// `r_i ~ (3 k / (4 pi rho))^(1/3)`. With `k` fixed and `n -> infinity`, `rho -> infinity`
/// and `r_i -> 0` like `n^(-1/3)`: the blur (bias) of the estimate vanishes while every disc
/// still covers `k` photons in expectation, so its noise does not grow.
///
/// Each photon's radius depends only on the point set, so the parallel result is
/// deterministic.
///
/// # Panics
/// When the radii do not fit in memory ([`adaptive_radii_cancellable`] reports it).
pub fn adaptive_radii(tree: &KdTree, k: usize, min_radius: f32, fallback_radius: f32) -> Vec<f32> {
    adaptive_radii_cancellable(
        tree,
        RadiusRule::Knn,
        k,
        min_radius,
        fallback_radius,
        &|_, _| {},
        None,
    )
    .unwrap_or_else(|e| panic!("{e}"))
    .expect("no cancel flag, so never cancelled")
}

/// How many neighbours a rule searches, and the factor its radius is scaled by, for `k`.
///
/// - [`RadiusRule::Knn`]: `k` and 1 (see [`adaptive_radii`]).
/// - [`RadiusRule::KnnExtrapolated`]: `m = max(1, floor(sqrt(k)))` and `(k / m)^(1/3)`. For a
///   locally uniform density the ball through the m-th neighbour holds m photons and a ball
///   holding k is `(k / m)^(1/3)` times wider, so the radius has the expectation of `Knn`'s
///   and the same consistency (`r ~ n^(-1/3)` at fixed k), from a search of `sqrt(k)`
///   photons: the pass costs `O(sqrt(k))` per photon instead of `O(k)`, at the price of a
///   noisier radius (that of an `m`-NN distance).
/// - [`RadiusRule::AreaRatio`]: `m` as above and `(k / m)^(1/2)`: Mitsuba 0.5/0.6's rule,
///   which scales the m-th distance as if the density were 2D. Its discs are `(k/m)^(1/6)`
///   wider than `Knn`'s (2.2x the area at k = 120): a ball holding about `k^(5/4)` photons.
///   Still consistent (every radius shrinks like `n^(-1/3)` at fixed k), but blurrier.
pub fn rule_search(rule: RadiusRule, k: usize) -> (usize, f32) {
    let m = ((k as f64).sqrt().floor() as usize).clamp(1, k.max(1));
    match rule {
        RadiusRule::Knn => (k, 1.0),
        RadiusRule::KnnExtrapolated => (m, cbrt(k as f32 / m as f32)),
        RadiusRule::AreaRatio => (m, (k as f32 / m as f32).sqrt()),
    }
}

/// [`adaptive_radii`] for any [`RadiusRule`], reporting `progress(done, total)` photons now
/// and then (from worker threads) and stopping early, with `Ok(None)`, once `cancel` is set:
/// at 1e8 photons the pass takes minutes. The radii do not depend on either. An error when
/// they do not fit in memory.
#[allow(clippy::too_many_arguments)]
pub fn adaptive_radii_cancellable(
    tree: &KdTree,
    rule: RadiusRule,
    k: usize,
    min_radius: f32,
    fallback_radius: f32,
    progress: &(dyn Fn(u64, u64) + Sync),
    cancel: Option<&AtomicBool>,
) -> Result<Option<Vec<f32>>, AllocError> {
    let n = tree.len();
    let mut radii = try_filled(n, 0.0f32, "the photon radii")?;
    let done = AtomicU64::new(0);
    let cancelled = || cancel.is_some_and(|c| c.load(Ordering::Relaxed));
    radii.par_chunks_mut(CHUNK).enumerate().for_each_init(
        KthScratch::default,
        |scratch: &mut KthScratch, (chunk, out)| {
            if cancelled() {
                return;
            }
            radii_into(
                tree,
                chunk * CHUNK,
                rule,
                k,
                min_radius,
                fallback_radius,
                out,
                scratch,
            );
            let before = done.fetch_add(out.len() as u64, Ordering::Relaxed);
            // Every 64 chunks (16k photons) is often enough for a bar and cheap.
            if (before / CHUNK as u64) % 64 == 0 {
                progress(before + out.len() as u64, n as u64);
            }
        },
    );
    Ok((!cancelled()).then_some(radii))
}

/// The radii of [`adaptive_radii`] for the consecutive slots `first..first + out.len()`, on
/// this thread: one chunk of the parallel pass (public for the k-NN benchmark).
pub fn adaptive_radii_into(
    tree: &KdTree,
    first: usize,
    k: usize,
    min_radius: f32,
    fallback_radius: f32,
    out: &mut [f32],
    scratch: &mut KthScratch,
) {
    radii_into(
        tree,
        first,
        RadiusRule::Knn,
        k,
        min_radius,
        fallback_radius,
        out,
        scratch,
    );
}

#[allow(clippy::too_many_arguments)]
fn radii_into(
    tree: &KdTree,
    first: usize,
    rule: RadiusRule,
    k: usize,
    min_radius: f32,
    fallback_radius: f32,
    out: &mut [f32],
    scratch: &mut KthScratch,
) {
    let (search, scale) = rule_search(rule, k);
    let mut previous = None;
    for (j, r) in out.iter_mut().enumerate() {
        let d = adaptive_radius(
            tree,
            first + j,
            search,
            0.0,
            fallback_radius,
            &mut previous,
            scratch,
        );
        *r = (d * scale).max(min_radius);
    }
}

/// The rule of [`adaptive_radii`] for one photon; `scratch` is the query's scratch space.
///
/// Only the k-th distance is needed, never the neighbours: the photon itself is at distance
/// 0, so with `m >= k` others the k-th nearest *other* photon is at the (k+1)-th smallest
/// distance over all photons, and with `m < k` the m-th at the n-th, whatever the ties.
fn adaptive_radius(
    tree: &KdTree,
    slot: usize,
    k: usize,
    min_radius: f32,
    fallback_radius: f32,
    previous: &mut Option<(Vec3, f32)>,
    scratch: &mut KthScratch,
) -> f32 {
    let others = tree.len() - 1;
    if others == 0 || k == 0 {
        let r = if others == 0 { fallback_radius } else { 0.0 };
        return r.max(min_radius);
    }
    let x = tree.points()[slot];
    let m = others.min(k);
    // The previous photon `p` (the slot before, spatially close in pre-order) has `m + 1`
    // points within `d_p`, all within `d_p + |x - p|` of `x` (triangle inequality), so that
    // is a bound on `x`'s (m+1)-th distance. Widened by 1e-5 relative (~80 ulps) for the
    // rounding of the f32 distances either side; the search checks it and, should it ever
    // be too tight, runs unbounded: the value is exact either way.
    let bound2 = previous.map_or(f32::INFINITY, |(p, d2p)| {
        let b = (d2p as f64).sqrt() + (x - p).as_dvec3().length();
        (b * b * (1.0 + 1e-5)) as f32
    });
    let d2 = tree
        .kth_nearest_dist2_below(x, m + 1, bound2, scratch)
        .unwrap_or_else(|| tree.kth_nearest_dist2(x, m + 1, scratch));
    *previous = Some((x, d2));
    let d_far = d2.sqrt();
    let r = if m >= k {
        d_far
    } else {
        d_far * cbrt(k as f32 / m as f32)
    };
    r.max(min_radius)
}

/// The same radius `r` for all `n` photons (the classic fixed-radius beam estimate).
pub fn fixed_radii(n: usize, r: f32) -> Vec<f32> {
    vec![r; n]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::powf;
    use crate::math::Vec3;
    use crate::photon::kdtree::dist2;
    use crate::photon::kdtree::tests::random_points;

    /// The oracle: sort the distances to all other photons, take the k-th.
    fn brute_radius(points: &[Vec3], i: usize, k: usize, min_r: f32, fallback: f32) -> f32 {
        let mut d: Vec<f32> = (0..points.len())
            .filter(|&j| j != i)
            .map(|j| dist2(points[i], points[j]))
            .collect();
        d.sort_unstable_by(f32::total_cmp);
        let m = d.len();
        let r = if m == 0 {
            fallback
        } else if k == 0 {
            0.0
        } else if m >= k {
            d[k - 1].sqrt()
        } else {
            d[m - 1].sqrt() * cbrt(k as f32 / m as f32)
        };
        r.max(min_r)
    }

    #[test]
    fn the_cancellable_pass_reports_progress_and_stops_when_cancelled() {
        let pts = random_points(40_000, 11);
        let tree = KdTree::build(&pts);
        let calls = std::sync::atomic::AtomicU64::new(0);
        let most = std::sync::atomic::AtomicU64::new(0);
        let progress = |done: u64, total: u64| {
            assert_eq!(total, 40_000);
            calls.fetch_add(1, Ordering::Relaxed);
            most.fetch_max(done, Ordering::Relaxed);
        };
        let go_on = AtomicBool::new(false);
        let radii = adaptive_radii_cancellable(
            &tree,
            RadiusRule::Knn,
            8,
            1e-6,
            0.1,
            &progress,
            Some(&go_on),
        );
        assert_eq!(radii, Ok(Some(adaptive_radii(&tree, 8, 1e-6, 0.1))));
        assert!(calls.load(Ordering::Relaxed) >= 2, "progress along the way");
        assert!(most.load(Ordering::Relaxed) <= 40_000);
        let stop = AtomicBool::new(true);
        assert_eq!(
            adaptive_radii_cancellable(
                &tree,
                RadiusRule::Knn,
                8,
                1e-6,
                0.1,
                &|_, _| {},
                Some(&stop)
            ),
            Ok(None)
        );
    }

    #[test]
    fn matches_brute_force_oracle() {
        for (n, k) in [(2000, 1), (2000, 16), (300, 50), (5, 3), (5, 10), (2, 7)] {
            let tree = KdTree::build(&random_points(n, n as u64 + k as u64));
            let radii = adaptive_radii(&tree, k, 1e-4, 0.5);
            for (i, &r) in radii.iter().enumerate() {
                assert_eq!(
                    r,
                    brute_radius(tree.points(), i, k, 1e-4, 0.5),
                    "n = {n}, k = {k}, i = {i}"
                );
            }
        }
    }

    /// The rule's radii against the oracle: the m-th distance times the rule's factor.
    #[test]
    fn extrapolated_rules_match_brute_force_and_knn_on_average() {
        let pts = random_points(3000, 5);
        let tree = KdTree::build(&pts);
        let rules = [RadiusRule::KnnExtrapolated, RadiusRule::AreaRatio];
        for rule in rules {
            for k in [1usize, 16, 120] {
                let (m, scale) = rule_search(rule, k);
                assert_eq!(m, ((k as f64).sqrt() as usize).max(1));
                let radii = adaptive_radii_cancellable(&tree, rule, k, 1e-4, 0.5, &|_, _| {}, None)
                    .unwrap()
                    .unwrap();
                for (i, &r) in radii.iter().enumerate().step_by(7) {
                    let expect = (brute_radius(tree.points(), i, m, 0.0, 0.5) * scale).max(1e-4);
                    assert_eq!(r, expect, "{rule:?} k = {k}, i = {i}");
                }
            }
        }
        // A uniform cloud: the extrapolated rule's mean radius is k-NN's within 5% (interior
        // photons only, farther from the box [0,4]x[0,2]x[0,1]'s faces than the radii, ~0.18:
        // at the edge neither rule sees a uniform density).
        let tree = KdTree::build(&random_points(20_000, 6));
        let k = 64;
        let mean = |rule| {
            let radii = adaptive_radii_cancellable(&tree, rule, k, 0.0, 1.0, &|_, _| {}, None)
                .unwrap()
                .unwrap();
            let inner: Vec<f32> = tree
                .points()
                .iter()
                .zip(&radii)
                .filter(|(p, _)| {
                    let d = (**p - Vec3::new(2.0, 1.0, 0.5)).abs();
                    d.x < 1.7 && d.y < 0.7 && d.z < 0.28
                })
                .map(|(_, &r)| r)
                .collect();
            inner.iter().sum::<f32>() / inner.len() as f32
        };
        let (knn, ext, area) = (
            mean(RadiusRule::Knn),
            mean(RadiusRule::KnnExtrapolated),
            mean(RadiusRule::AreaRatio),
        );
        assert!(
            (ext / knn - 1.0).abs() < 0.05,
            "knn {knn} vs extrapolated {ext}"
        );
        // The area ratio's discs are (k/m)^(1/6) = 8^(1/6) = 1.41 times wider.
        assert!(
            (area / knn / powf(8f32, 1.0 / 6.0) - 1.0).abs() < 0.05,
            "area {area}"
        );
    }

    #[test]
    fn regular_grid_gives_the_grid_distance() {
        let h = 0.25f32;
        let pts: Vec<Vec3> = (0..1000)
            .map(|i| Vec3::new((i % 10) as f32, (i / 10 % 10) as f32, (i / 100) as f32) * h)
            .collect();
        let tree = KdTree::build(&pts);
        // An interior grid point has 6 neighbours at h, then 12 at h sqrt 2, then 8 at h sqrt 3.
        for (k, expect) in [(6, h), (18, h * 2f32.sqrt()), (26, h * 3f32.sqrt())] {
            let radii = adaptive_radii(&tree, k, 0.0, 1.0);
            for (slot, &orig) in tree.order().iter().enumerate() {
                let c = [orig % 10, orig / 10 % 10, orig / 100];
                if c.iter().all(|&c| (1..9).contains(&c)) {
                    assert!(
                        (radii[slot] - expect).abs() < 1e-6,
                        "k = {k}: {} vs {expect}",
                        radii[slot]
                    );
                }
            }
        }
    }

    #[test]
    fn k_beyond_n_gives_finite_extrapolated_radii() {
        let pts = [Vec3::ZERO, Vec3::X, Vec3::new(0.0, 2.0, 0.0)];
        let tree = KdTree::build(&pts);
        let radii = adaptive_radii(&tree, 16, 0.0, 1.0);
        for &r in &radii {
            assert!(r.is_finite() && r > 0.0);
        }
        let single = adaptive_radii(&KdTree::build(&[Vec3::ONE]), 16, 0.01, 0.7);
        assert_eq!(single, vec![0.7]);
        assert!(adaptive_radii(&KdTree::build(&[]), 16, 0.01, 0.7).is_empty());
        // Two photons at distance 1, k = 8: m = 1, r = 1 * 8^(1/3) = 2.
        let two = adaptive_radii(&KdTree::build(&[Vec3::ZERO, Vec3::X]), 8, 0.0, 1.0);
        assert_eq!(two, vec![2.0, 2.0]);
    }

    #[test]
    fn coincident_photons_get_min_radius() {
        for n in [2, 10, 100, 5000] {
            let tree = KdTree::build(&vec![Vec3::splat(0.5); n]);
            let radii = adaptive_radii(&tree, 32, 1e-3, 1.0);
            assert!(radii.iter().all(|&r| r == 1e-3), "n = {n}");
        }
    }

    #[test]
    fn fixed_radii_are_fixed() {
        assert_eq!(fixed_radii(3, 0.2), vec![0.2; 3]);
    }
}

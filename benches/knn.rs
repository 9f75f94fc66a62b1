//! k-NN and build time: beamrad's one-photon-per-node kD-tree against kiddo's
//! `ImmutableKdTree` (kiddo's recommended, fastest-querying tree for points known up front:
//! bucketed leaves of 32, Eytzinger stems), on the same points and the same queries.
//!
//! `cargo bench --bench knn` (short settings: 10 samples, ~2 s per benchmark).

use std::hint::black_box;
use std::num::NonZeroUsize;
use std::time::Duration;

use beamrad::math::Vec3;
use beamrad::photon::kdtree::{KdTree, KthScratch, Neighbor};
use beamrad::photon::radius::adaptive_radii_into;
use beamrad::rng::{Domain, Rng};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use kiddo::{ImmutableKdTree, SquaredEuclidean};

const QUERIES: usize = 2000;

fn random_points(n: usize, seed: u64) -> Vec<Vec3> {
    let mut rng = Rng::new(seed, Domain::Test, 0);
    (0..n)
        .map(|_| Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32()))
        .collect()
}

fn as_arrays(points: &[Vec3]) -> Vec<[f32; 3]> {
    points.iter().map(|p| p.to_array()).collect()
}

fn kiddo_tree(points: &[[f32; 3]]) -> ImmutableKdTree<f32, 3> {
    ImmutableKdTree::new_from_slice(points).expect("kiddo build")
}

fn configure(c: &mut Criterion) -> Criterion {
    std::mem::take(c)
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
}

fn bench_build(c: &mut Criterion) {
    let mut group = c.benchmark_group("build");
    for n in [100_000, 1_000_000] {
        let points = random_points(n, 1);
        let arrays = as_arrays(&points);
        group.throughput(Throughput::Elements(n as u64));
        group.bench_with_input(BenchmarkId::new("beamrad", n), &points, |b, p| {
            b.iter(|| KdTree::build(black_box(p)))
        });
        group.bench_with_input(BenchmarkId::new("kiddo", n), &arrays, |b, p| {
            b.iter(|| kiddo_tree(black_box(p)))
        });
    }
    group.finish();
}

fn bench_knn(c: &mut Criterion) {
    let mut group = c.benchmark_group("knn");
    for n in [100_000, 1_000_000] {
        let points = random_points(n, 1);
        let queries = random_points(QUERIES, 2);
        let ours = KdTree::build(&points);
        let theirs = kiddo_tree(&as_arrays(&points));
        for k in [32, 64] {
            let nk = NonZeroUsize::new(k).unwrap();
            // Same answers before timing: the k-th distance of every query agrees.
            let mut out = Vec::new();
            for q in &queries {
                ours.k_nearest(*q, k, &mut out);
                let kd = theirs
                    .query(&q.to_array())
                    .nearest_n::<SquaredEuclidean<f32>>(nk)
                    .execute();
                assert_eq!(out.last().unwrap().dist2, kd.last().unwrap().distance);
            }
            group.throughput(Throughput::Elements(QUERIES as u64));
            group.bench_function(BenchmarkId::new(format!("beamrad/k{k}"), n), |b| {
                let mut out: Vec<Neighbor> = Vec::with_capacity(k);
                b.iter(|| {
                    let mut acc = 0.0f32;
                    for q in &queries {
                        ours.k_nearest(*q, k, &mut out);
                        acc += out[k - 1].dist2;
                    }
                    black_box(acc)
                })
            });
            group.bench_function(BenchmarkId::new(format!("kiddo/k{k}"), n), |b| {
                let mut scratch = theirs.create_scratch::<SquaredEuclidean<f32>>();
                b.iter(|| {
                    let mut acc = 0.0f32;
                    for q in &queries {
                        let r = theirs
                            .query(&q.to_array())
                            .nearest_n::<SquaredEuclidean<f32>>(nk)
                            .with_scratch(&mut scratch)
                            .execute();
                        acc += r[k - 1].distance;
                    }
                    black_box(acc)
                })
            });
        }
    }
    group.finish();
}

/// Adaptive-radius queries (each photon's own position) in tree order against input order:
/// does the pre-order layout already give coherent queries?
fn bench_query_order(c: &mut Criterion) {
    let mut group = c.benchmark_group("query_order");
    let n = 1_000_000;
    let k = 32;
    let points = random_points(n, 3);
    let tree = KdTree::build(&points);
    let count = 20_000;
    let tree_order: Vec<Vec3> = tree.points()[..count].to_vec();
    // Input order of the same photons: random positions, so consecutive queries are far apart.
    let mut input_order: Vec<Vec3> = tree.order()[..count]
        .iter()
        .map(|&i| points[i as usize])
        .collect();
    input_order.sort_by_key(|p| ((p.x * 1e6) as u32).wrapping_mul(2_654_435_761));
    group.throughput(Throughput::Elements(count as u64));
    for (name, qs) in [("tree_order", &tree_order), ("scattered", &input_order)] {
        group.bench_function(name, |b| {
            let mut out = Vec::with_capacity(k + 1);
            b.iter(|| {
                let mut acc = 0.0f32;
                for q in qs.iter() {
                    tree.k_nearest(*q, k + 1, &mut out);
                    acc += out[k].dist2;
                }
                black_box(acc)
            })
        });
    }
    group.finish();
}

/// The adaptive-radius pass (each photon's distance to its k-th nearest other photon, i.e.
/// the (k+1)-th over all points), single-threaded, on the same points and the same queries
/// in the same order (tree order, spatially coherent) for both trees: beamrad's dedicated
/// k-th-distance query, its sorted k-NN, and kiddo's `nearest_n` on queries spread over the
/// tree, then both on a window of consecutive photons (`*_window`).
fn bench_radius_pass(c: &mut Criterion) {
    let mut group = c.benchmark_group("radius_pass");
    let k = 32;
    let nk = NonZeroUsize::new(k + 1).unwrap();
    let count = 20_000;
    for n in [100_000, 1_000_000] {
        let points = random_points(n, 4);
        let ours = KdTree::build(&points);
        let theirs = kiddo_tree(&as_arrays(&points));
        // Queries spread over the whole tree: every (n / count)-th slot, in tree order.
        let queries: Vec<Vec3> = ours.points().iter().step_by(n / count).copied().collect();
        let mut scratch = KthScratch::default();
        // kiddo's k-th distance, the check of every beamrad answer before timing.
        let kiddo_kth = |q: &Vec3| {
            let kd = theirs
                .query(&q.to_array())
                .nearest_n::<SquaredEuclidean<f32>>(nk)
                .execute();
            kd.last().unwrap().distance
        };
        for q in &queries {
            assert_eq!(
                ours.kth_nearest_dist2(*q, k + 1, &mut scratch),
                kiddo_kth(q)
            );
        }
        group.throughput(Throughput::Elements(queries.len() as u64));
        group.bench_function(BenchmarkId::new("beamrad_kth", n), |b| {
            b.iter(|| {
                let mut acc = 0.0f32;
                for q in &queries {
                    acc += ours.kth_nearest_dist2(*q, k + 1, &mut scratch);
                }
                black_box(acc)
            })
        });
        group.bench_function(BenchmarkId::new("beamrad_sorted", n), |b| {
            let mut out: Vec<Neighbor> = Vec::with_capacity(k + 1);
            b.iter(|| {
                let mut acc = 0.0f32;
                for q in &queries {
                    ours.k_nearest(*q, k + 1, &mut out);
                    acc += out[k].dist2;
                }
                black_box(acc)
            })
        });
        group.bench_function(BenchmarkId::new("kiddo", n), |b| {
            let mut scratch = theirs.create_scratch::<SquaredEuclidean<f32>>();
            b.iter(|| {
                let mut acc = 0.0f32;
                for q in &queries {
                    let r = theirs
                        .query(&q.to_array())
                        .nearest_n::<SquaredEuclidean<f32>>(nk)
                        .with_scratch(&mut scratch)
                        .execute();
                    acc += r[k].distance;
                }
                black_box(acc)
            })
        });

        // The pass as the renderer runs it: a window of consecutive slots in tree order
        // (each query a photon, its neighbour the previous query), through
        // `adaptive_radii_into` (which bounds each search by the previous photon's radius),
        // against kiddo on the same queries in the same order.
        let first = n / 2 - count / 2;
        let window = &ours.points()[first..first + count];
        let mut radii = vec![0.0f32; count];
        adaptive_radii_into(&ours, first, k, 0.0, 1.0, &mut radii, &mut scratch);
        for (q, &r) in window.iter().zip(&radii) {
            assert_eq!(r, kiddo_kth(q).sqrt());
        }
        group.throughput(Throughput::Elements(count as u64));
        group.bench_function(BenchmarkId::new("beamrad_window", n), |b| {
            b.iter(|| {
                adaptive_radii_into(&ours, first, k, 0.0, 1.0, &mut radii, &mut scratch);
                black_box(radii[count - 1])
            })
        });
        group.bench_function(BenchmarkId::new("kiddo_window", n), |b| {
            let mut scratch = theirs.create_scratch::<SquaredEuclidean<f32>>();
            b.iter(|| {
                for (q, r) in window.iter().zip(radii.iter_mut()) {
                    let kd = theirs
                        .query(&q.to_array())
                        .nearest_n::<SquaredEuclidean<f32>>(nk)
                        .with_scratch(&mut scratch)
                        .execute();
                    *r = kd[k].distance.sqrt();
                }
                black_box(radii[count - 1])
            })
        });
    }
    group.finish();
}

fn benches(c: &mut Criterion) {
    let mut c = configure(c);
    bench_build(&mut c);
    bench_knn(&mut c);
    bench_query_order(&mut c);
    bench_radius_pass(&mut c);
}

criterion_group!(knn, benches);
criterion_main!(knn);

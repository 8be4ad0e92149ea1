//! Time [`frenet::build`] on a 1,130-candidate lattice along a curved route:
//! `cargo run --release -p frenet --example build_once [copies] [threads]`.
use std::time::Instant;

fn main() {
    let mut args = std::env::args().skip(1);
    let copies: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(1);
    let threads: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(1);
    let n = 800;
    let s: Vec<f64> = (0..n).map(|i| i as f64 * 0.5).collect();
    let h: Vec<f64> = s.iter().map(|v| (v / 40.0).sin()).collect();
    let k: Vec<f64> = s.iter().map(|v| (v / 40.0).cos() / 40.0).collect();
    let (mut x, mut y) = (vec![0.0; n], vec![0.0; n]);
    for i in 1..n {
        x[i] = x[i - 1] + 0.5 * h[i - 1].cos();
        y[i] = y[i - 1] + 0.5 * h[i - 1].sin();
    }
    let r = frenet::Reference {
        s: &s,
        x: &x,
        y: &y,
        heading: &h,
        curvature: &k,
    };
    let (mut v, mut d, mut t) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..copies {
        for c in 0..1_130 {
            v.push((c % 25) as f64 * 0.5);
            d.push((c / 25 % 5) as f64 * 0.5 - 1.0);
            t.push(1.0 + (c / 125 % 8) as f64 * 0.5);
        }
    }
    let start = frenet::Start {
        s0: 10.0,
        d0: 0.2,
        speed: 7.0,
        acceleration: 0.5,
        slope: 0.1,
        blend: 10.0,
    };
    let grid = frenet::Grid {
        steps: 50,
        dt: 0.1,
        substeps: 4,
    };
    let mut times = Vec::new();
    for _ in 0..200 {
        let t0 = Instant::now();
        let out = frenet::build(&r, &start, &v, &d, &t, &grid, threads).expect("valid input");
        std::hint::black_box(out);
        times.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    println!(
        "{} candidates, {threads} thread(s): median {:.3} ms, min {:.3} ms",
        v.len(),
        times[100],
        times[0]
    );
}

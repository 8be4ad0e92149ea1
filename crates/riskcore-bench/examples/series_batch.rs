//! The tetrachoric series one element at a time against eight in lanes (AVX-512 build when the CPU
//! has it), on random elements. `cargo run --release -p riskcore-bench --example series_batch`.
use riskcore::bvn::{SERIES_LANES, SeriesElement, tetrachoric_batch, tetrachoric_rectangles};
use std::time::Instant;

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn elements(n: usize, rho_max: f64) -> Vec<SeriesElement> {
    let mut rng = Rng(0x9e3779b97f4a7c15);
    (0..n)
        .map(|_| {
            let rho = (2.0 * rng.next() - 1.0) * rho_max;
            let mut rects = [[0.0; 4]; 3];
            let (cx, cy) = (8.0 * rng.next() - 4.0, 8.0 * rng.next() - 4.0);
            for (r, rect) in rects.iter_mut().enumerate() {
                let (w, h) = (0.5 + 2.0 * rng.next(), 0.3 + 1.0 * rng.next());
                let x0 = cx + 0.7 * r as f64;
                *rect = [x0 - w, x0 + w, cy - h, cy + h];
            }
            SeriesElement { rects, n: 3, rho }
        })
        .collect()
}

#[inline(always)]
fn one_at_a_time(els: &[SeriesElement]) -> f64 {
    let mut s = 0.0;
    for e in els {
        for p in tetrachoric_rectangles(&e.rects, e.n, e.rho) {
            s += p;
        }
    }
    s
}

#[inline(always)]
fn batched(els: &[SeriesElement]) -> f64 {
    let mut s = 0.0;
    for chunk in els.chunks_exact(SERIES_LANES) {
        let b: &[SeriesElement; SERIES_LANES] = chunk.try_into().unwrap();
        for r in tetrachoric_batch(b) {
            for p in r {
                s += p;
            }
        }
    }
    s
}

#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
fn one_512(els: &[SeriesElement]) -> f64 {
    one_at_a_time(els)
}
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
fn batch_512(els: &[SeriesElement]) -> f64 {
    batched(els)
}
#[target_feature(enable = "avx2,fma")]
fn one_256(els: &[SeriesElement]) -> f64 {
    one_at_a_time(els)
}
#[target_feature(enable = "avx2,fma")]
fn batch_256(els: &[SeriesElement]) -> f64 {
    batched(els)
}

fn best_of(f: &dyn Fn() -> f64) -> (f64, f64) {
    let mut best = f64::INFINITY;
    let mut v = 0.0;
    for _ in 0..15 {
        let t = Instant::now();
        v = std::hint::black_box(f());
        best = best.min(t.elapsed().as_secs_f64());
    }
    (best, v)
}

fn load(path: &str) -> Vec<SeriesElement> {
    let text = std::fs::read_to_string(path).expect("element file");
    let mut out: Vec<SeriesElement> = text
        .lines()
        .map(|l| {
            let v: Vec<f64> = l.split(' ').map(|x| x.parse().unwrap()).collect();
            let mut rects = [[0.0; 4]; 3];
            for r in 0..3 {
                for i in 0..4 {
                    rects[r][i] = v[2 + 4 * r + i];
                }
            }
            SeriesElement {
                rects,
                n: v[0] as usize,
                rho: v[1],
            }
        })
        .collect();
    out.truncate(out.len() / SERIES_LANES * SERIES_LANES);
    out
}

fn main() {
    let files: Vec<String> = std::env::args().skip(1).collect();
    let sets: Vec<(String, Vec<SeriesElement>)> = if files.is_empty() {
        [0.1, 0.3, 0.5]
            .iter()
            .map(|&r| (format!("|rho| <= {r}"), elements(80_000, r)))
            .collect()
    } else {
        files.iter().map(|f| (f.clone(), load(f))).collect()
    };
    for (rho_max, els) in sets {
        let n = els.len() as f64;
        // SAFETY: the CPU has these features (checked).
        assert!(std::arch::is_x86_feature_detected!("avx512f"));
        let rows: [(&str, &dyn Fn() -> f64); 4] = [
            ("avx512 one", &|| unsafe { one_512(&els) }),
            ("avx512 batch", &|| unsafe { batch_512(&els) }),
            ("avx2 one", &|| unsafe { one_256(&els) }),
            ("avx2 batch", &|| unsafe { batch_256(&els) }),
        ];
        let mut first = None;
        for (name, f) in rows {
            let (t, v) = best_of(f);
            let base = *first.get_or_insert(t);
            println!(
                "{rho_max}: {name:13} {:7.1} ns/element  x{:.2}  (sum {v:.12})",
                1e9 * t / n,
                base / t
            );
        }
    }
}

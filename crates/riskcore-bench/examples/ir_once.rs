//! One scoring call of a named workload on one thread, for callgrind instruction counts:
//! `valgrind --tool=callgrind target/release/examples/ir_once dense`.
fn main() {
    let name = std::env::args().nth(1).unwrap_or_else(|| "dense".into());
    let wl = match name.as_str() {
        "intersection" => riskcore_bench::workloads::intersection(),
        "multi_modal" => riskcore_bench::workloads::multi_modal(),
        _ => riskcore_bench::workloads::dense(),
    };
    let scene = wl.scene();
    let config = riskcore::RiskConfig::default();
    let out = riskcore::score(&scene, &config, Some(1)).expect("valid workload");
    let h = out.max_prob.iter().fold(0.0f64, |a, p| a + p);
    println!("{name}: sum max_prob {h:.17e}");
}

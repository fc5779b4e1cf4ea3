//! A long fixed-gait walk printing per-cycle current: `... --example longwalk -- TERRAIN LH SL CYCLES`
use terrastride_gait::cpg::GaitParams;
use terrastride_sim::terrain::Terrain;
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().collect();
    let t = Terrain::builtin(&a[1])?;
    let p = GaitParams {
        leg_height_m: a[2].parse::<f64>()? * 1e-3,
        stride_m: a[3].parse::<f64>()? * 1e-3,
        frequency_hz: 1.0,
    };
    let r = terrastride_lab::experiments::measure_gait(&t, 1, p, a[4].parse()?)?;
    for c in &r.cycles {
        println!("{} {:?} {:?}", c.cycle, c.current_a, c.cost_of_transport);
    }
    Ok(())
}

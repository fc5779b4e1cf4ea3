//! Terrain-change course: `cargo run --release -p terrastride-lab --example course -- SEED`
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let seed: u64 = std::env::args().nth(1).map_or(Ok(1), |s| s.parse())?;
    let mut spec = terrastride_lab::course::CourseSpec::default();
    if let Some(p) = std::env::args().nth(2) {
        spec.patches = p.split(',').map(String::from).collect();
    }
    let r = terrastride_lab::course::course_on_sim(&spec, seed)?;
    println!("{:#?}\n{:#?}", r.patches, r.detections);
    Ok(())
}

//! `characterise` and `optimum` split into parts and merged give the report of the whole
//! run, field for field, after a round trip through the parts' JSON; parts that do not make
//! one run are refused.

use terrastride_lab::experiments::{CharacteriseSpec, characterise_on_terrain, optimum_on_terrain};
use terrastride_lab::reproduce::{MergeError, Shard};
use terrastride_lab::sim::{Engine, Simulator};
use terrastride_lab::split::{
    SplitCommand, SplitPart, SplitReport, SplitRun, TerrainSource, merge, run_part,
};

fn parts(run: &SplitRun, n: usize) -> Vec<SplitPart> {
    (1..=n)
        .map(|k| {
            let p = run_part(run, Shard { index: k, count: n }, &|_, _| {}).unwrap();
            // Through the JSON a part is written as.
            serde_json::from_str(&serde_json::to_string(&p).unwrap()).unwrap()
        })
        .collect()
}

fn run_of(command: SplitCommand, terrain: &str, seed: u64) -> SplitRun {
    SplitRun {
        command,
        terrain: TerrainSource::builtin(terrain).unwrap(),
        engine: Engine::Rapier,
        seed,
    }
}

#[test]
fn a_sweep_in_three_parts_is_the_whole_sweep() {
    let spec = CharacteriseSpec {
        leg_heights_mm: vec![20.0, 40.0],
        strides_mm: vec![80.0, 140.0, 180.0],
        cycles: 2,
        ..CharacteriseSpec::default()
    };
    let whole = characterise_on_terrain(
        &terrastride_sim::terrain::Terrain::builtin("grass").unwrap(),
        Simulator::new(Engine::Rapier, 4),
        &spec,
        &|| {},
    )
    .unwrap();
    let run = run_of(SplitCommand::Characterise { spec }, "grass", 4);
    let mut p = parts(&run, 3);
    // Five trials in three parts: 0 and 3, 1 and 4, 2.
    let sizes: Vec<usize> = p.iter().map(|p| p.walks.len()).collect();
    assert_eq!(sizes, [2, 2, 1]);
    p.reverse();
    let SplitReport::Characterise(merged) = merge(p, &|_, _| {}).unwrap() else {
        panic!("not a sweep");
    };
    assert_eq!(merged, whole);
}

#[test]
fn an_optimum_search_in_three_parts_is_the_whole_search() {
    let whole = optimum_on_terrain(
        &terrastride_sim::terrain::Terrain::builtin("mulch").unwrap(),
        Simulator::new(Engine::Rapier, 2),
        2,
        1.0,
        &|_, _| {},
    )
    .unwrap();
    let run = run_of(
        SplitCommand::Optimum {
            cycles: 2,
            frequency_hz: 1.0,
        },
        "mulch",
        2,
    );
    let p = parts(&run, 3);
    let grid: usize = p.iter().map(|p| p.walks.len()).sum();
    assert_eq!(grid, 16);
    let SplitReport::Optimum(merged) = merge(p, &|_, _| {}).unwrap() else {
        panic!("not an optimum search");
    };
    assert!(merged.points.len() > 16, "the merge walked the refinement");
    assert_eq!(merged, whole);
}

#[test]
fn parts_that_do_not_make_one_run_are_refused() {
    let spec = CharacteriseSpec {
        leg_heights_mm: vec![30.0],
        strides_mm: vec![120.0],
        cycles: 2,
        ..CharacteriseSpec::default()
    };
    let run = run_of(SplitCommand::Characterise { spec }, "concrete", 1);
    let p = parts(&run, 2);
    let missing = merge(vec![p[0].clone()], &|_, _| {}).unwrap_err();
    assert!(
        matches!(&missing, MergeError::Missing(m) if m == &["2/2"]),
        "{missing}"
    );
    let twice = merge(vec![p[0].clone(), p[0].clone()], &|_, _| {}).unwrap_err();
    assert!(matches!(twice, MergeError::Twice(_)), "{twice}");
    let mut other = p[1].clone();
    other.run.seed = 2;
    let e = merge(vec![p[0].clone(), other], &|_, _| {}).unwrap_err();
    assert!(matches!(e, MergeError::OtherRun { .. }), "{e}");
    let mut moved = p[1].clone();
    moved.walks[0].0 = 0;
    let e = merge(vec![p[0].clone(), moved], &|_, _| {}).unwrap_err();
    assert!(matches!(e, MergeError::WrongJobs(_)), "{e}");
    assert!(merge(Vec::new(), &|_, _| {}).is_err());
}

#[test]
fn a_part_with_a_gait_that_did_not_move_reads_back_and_merges() {
    // An optimum's gait that did not move forward has an infinite c_T; its part must read
    // back as written, and the merged search leave it out of the best.
    let run = run_of(
        SplitCommand::Optimum {
            cycles: 2,
            frequency_hz: 1.0,
        },
        "concrete",
        1,
    );
    let mut p: Vec<SplitPart> = (1..=2)
        .map(|k| run_part(&run, Shard { index: k, count: 2 }, &|_, _| {}).unwrap())
        .collect();
    let terrastride_lab::split::WalkOutcome::Walked(r) = &mut p[0].walks[0].1 else {
        panic!("a failed walk");
    };
    r.window.cost_of_transport = f64::INFINITY;
    let back: Vec<SplitPart> = p
        .iter()
        .map(|p| serde_json::from_str(&serde_json::to_string(p).unwrap()).unwrap())
        .collect();
    assert_eq!(back, p);
    let SplitReport::Optimum(merged) = merge(back, &|_, _| {}).unwrap() else {
        panic!("not an optimum search");
    };
    assert!(merged.points[0].cost_of_transport.is_infinite());
    assert!(merged.best.cost_of_transport.is_finite());
    let text = serde_json::to_string(&merged).unwrap();
    assert!(text.contains(r#""cost_of_transport":"inf""#), "{text}");
}

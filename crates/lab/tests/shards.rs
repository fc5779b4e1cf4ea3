//! A run split into parts (`reproduce --shard K/N`) and joined (`merge`) gives the results of
//! the whole run, field for field, after a round trip through the parts' JSON files; parts
//! that do not make one run are refused; the report names an optimum's failed gaits.

use terrastride_lab::adapt::{AdaptSpec, ObjectiveKind};
use terrastride_lab::experiments::CharacteriseSpec;
use terrastride_lab::reproduce::{
    MergeError, ReproduceSpec, Shard, ShardResults, merge, plan, run, run_shard,
};

/// A small run: one terrain, one seed, two sweep trials, short windows.
fn small() -> ReproduceSpec {
    let mut adapt = AdaptSpec::new(ObjectiveKind::Cot);
    adapt.initial_cycles = 3;
    adapt.min_adapt_cycles = 3;
    adapt.max_adapt_cycles = 6;
    adapt.adapted_cycles = 3;
    ReproduceSpec {
        terrains: vec!["concrete".into()],
        seeds: vec![1],
        seed: 1,
        characterise: CharacteriseSpec {
            leg_heights_mm: vec![30.0],
            strides_mm: vec![120.0],
            cycles: 2,
            ..CharacteriseSpec::default()
        },
        adapt,
        optimum_cycles: 2,
        course_patch_m: 0.3,
        change_course: None,
        engine: Default::default(),
    }
}

/// Through the JSON a part is written as.
fn round_trip(part: &ShardResults) -> ShardResults {
    serde_json::from_str(&serde_json::to_string(part).unwrap()).unwrap()
}

#[test]
fn three_parts_merged_are_the_whole_run() {
    let spec = small();
    let whole = run(&spec, &|_| {}).unwrap();
    let parts: Vec<ShardResults> = (1..=3)
        .map(|index| {
            let part = run_shard(&spec, Shard { index, count: 3 }, &|_| {}).unwrap();
            round_trip(&part)
        })
        .collect();
    // Every job in exactly one part.
    let jobs: usize = parts.iter().map(|p| p.outputs.len()).sum();
    assert_eq!(jobs, plan(&spec).len());
    assert!(parts.iter().all(|p| !p.outputs.is_empty()));
    // In any order of the parts.
    let mut reversed = parts.clone();
    reversed.reverse();
    let merged = merge(reversed).unwrap();
    let without_wall = |mut r: terrastride_lab::reproduce::ReproduceResults| {
        r.wall_s = 0.0;
        serde_json::to_string(&r).unwrap()
    };
    assert_eq!(without_wall(merged), without_wall(whole.clone()));

    // The report of a run names a gait its optimum search left out, and why.
    let mut with_failure = whole;
    with_failure.optimum[0]
        .failed
        .push(terrastride_lab::experiments::FailedGait {
            leg_height_mm: 50.0,
            stride_mm: 78.2,
            reason: "the robot tipped over".into(),
        });
    let (blocks, _) = terrastride_lab::report::build(&with_failure);
    let md = terrastride_lab::report::to_markdown(&blocks);
    assert!(
        md.contains("On concrete, the walk at L_H 50.0 mm, S_L 78.2 mm failed and is left out of the search: the robot tipped over."),
        "{md}"
    );
    // The report names the engine the run walked on.
    assert!(md.contains("the articulated body on rapier3d"), "{md}");
    with_failure.spec.engine = terrastride_lab::sim::Engine::Mujoco;
    let md = terrastride_lab::report::to_markdown(&terrastride_lab::report::build(&with_failure).0);
    assert!(
        md.contains("the articulated body on MuJoCo") && !md.contains("rapier3d"),
        "{md}"
    );

    // Parts that do not make one run.
    let missing = merge(parts[..2].to_vec()).unwrap_err();
    assert!(
        matches!(&missing, MergeError::Missing(m) if m == &["3/3"]),
        "{missing}"
    );
    let twice = merge(vec![parts[0].clone(), parts[0].clone(), parts[1].clone()]).unwrap_err();
    assert!(matches!(twice, MergeError::Twice(_)), "{twice}");
    let mut other = parts[2].clone();
    other.spec.seed = 2;
    let e = merge(vec![parts[0].clone(), parts[1].clone(), other]).unwrap_err();
    assert!(matches!(e, MergeError::OtherRun { .. }), "{e}");
    let mut short = parts[1].clone();
    short.outputs.pop();
    let e = merge(vec![parts[0].clone(), short, parts[2].clone()]).unwrap_err();
    assert!(matches!(e, MergeError::WrongJobs(_)), "{e}");
}

#[test]
fn a_shard_is_k_of_n_with_k_from_1_to_n() {
    assert_eq!(Shard::parse("2/8").unwrap(), Shard { index: 2, count: 8 });
    for bad in ["0/3", "4/3", "3", "a/b", "1/0", ""] {
        assert!(Shard::parse(bad).is_err(), "{bad}");
    }
    // Every N-th job from the K-th: the parts cover the plan once.
    let plan = plan(&ReproduceSpec::default());
    let mut all: Vec<_> = (1..=4)
        .flat_map(|index| Shard { index, count: 4 }.jobs(&plan))
        .collect();
    assert_eq!(all.len(), plan.len());
    all.sort_by_key(|j| format!("{j:?}"));
    all.dedup();
    assert_eq!(all.len(), plan.len());
}

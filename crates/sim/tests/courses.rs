//! Course files: patches from built-ins, from terrain files beside the course, or their own
//! tables, each with a name; what cannot be a patch is refused with the field.

use terrastride_sim::terrain::Terrain;

fn dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("terrastride-courses-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn a_course_names_its_patches_and_takes_terrain_files_as_patches() {
    let d = dir("named");
    let grass = Terrain::builtin("grass").unwrap();
    let text = terrastride_sim::terrain::builtin_toml("grass")
        .unwrap()
        .replacen("name = \"grass\"", "name = \"meadow\"", 1);
    std::fs::write(d.join("meadow.toml"), text).unwrap();
    let course = d.join("course.toml");
    std::fs::write(
        &course,
        "name = \"c\"\n[[patches]]\nstart_x = 0.0\nbuiltin = \"concrete\"\n\
         [[patches]]\nstart_x = 5.0\nfile = \"meadow.toml\"\n\
         [[patches]]\nstart_x = 9.0\nname = \"wet\"\nbuiltin = \"carpet\"\n",
    )
    .unwrap();
    let t = Terrain::from_file(&course).unwrap();
    assert_eq!(t.patch_names, ["concrete", "meadow", "wet"]);
    // The file's ground is grass's, to the bit.
    assert_eq!(t.patches[1].1, grass.patches[0].1);
    assert_eq!(t.patch_at(6.0), 1);
    // A uniform terrain's one patch carries its name.
    assert_eq!(grass.patch_names, ["grass"]);
}

#[test]
fn what_cannot_be_a_patch_is_refused_with_the_field() {
    let d = dir("refused");
    std::fs::write(
        d.join("inner.toml"),
        "name = \"inner\"\n[[patches]]\nstart_x = 0.0\nbuiltin = \"grass\"\n\
         [[patches]]\nstart_x = 3.0\nbuiltin = \"mulch\"\n",
    )
    .unwrap();
    let try_course = |body: &str| {
        let p = d.join("course.toml");
        std::fs::write(
            &p,
            format!("name = \"c\"\n[[patches]]\nstart_x = 0.0\n{body}"),
        )
        .unwrap();
        Terrain::from_file(&p).unwrap_err().to_string()
    };
    let e = try_course("file = \"inner.toml\"\n");
    assert!(
        e.contains("patches[0].file") && e.contains("uniform"),
        "{e}"
    );
    let e = try_course("file = \"missing.toml\"\n");
    assert!(e.contains("missing.toml"), "{e}");
    let e = try_course("builtin = \"grass\"\nfile = \"inner.toml\"\n");
    assert!(e.contains("patches[0].file"), "{e}");
    // Without a folder a file patch has nothing to be relative to.
    let e = Terrain::from_toml_str(
        "name = \"c\"\n[[patches]]\nstart_x = 0.0\nfile = \"x.toml\"\n",
        "text",
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("a file patch needs the course loaded from a file"),
        "{e}"
    );
}

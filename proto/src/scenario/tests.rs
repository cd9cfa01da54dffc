use super::*;

const GOOD: &str = r#"
[formation]
n = 5
d = 0.8
alpha_deg = 135.0

[start]
center = [-20.0, 3.5]

[goal]
position = [22.0, 3.5]

[world.narrow_passage]
width = 0.7
"#;

fn parse(text: &str) -> Result<Scenario, ScenarioError> {
    Scenario::parse(text, Path::new("test.toml"))
}

#[test]
fn good_file_parses_with_defaults() {
    let s = parse(GOOD).unwrap();
    assert_eq!(s.n, 5);
    assert_eq!(s.params.gains, Gains::default());
    assert_eq!(s.world.obstacles.len(), 2);
    assert!((s.params.alpha - 3.0 * std::f64::consts::FRAC_PI_4).abs() < 1e-15);
    assert_eq!(s.name, "test");
}

fn invalid_field(text: &str) -> String {
    let e = parse(text).unwrap_err();
    let msg = e.to_string();
    assert!(msg.starts_with("test.toml"), "{msg}");
    e.field().unwrap().to_owned()
}

#[test]
fn unknown_key_is_rejected_with_its_name() {
    let e = parse(&GOOD.replace("n = 5", "n = 5\nwingspan = 3")).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("wingspan") && msg.contains("unknown field"),
        "{msg}"
    );
    assert_eq!(e.field(), Some("formation.wingspan"));
}

#[test]
fn wrong_type_names_field() {
    let e = parse(&GOOD.replace("d = 0.8", "d = \"wide\"")).unwrap_err();
    assert_eq!(e.field(), Some("formation.d"), "{e}");
}

#[test]
fn malformed_toml_is_an_error() {
    assert!(matches!(
        parse("[formation\nn = 5"),
        Err(ScenarioError::Parse { .. })
    ));
}

#[test]
fn vehicles_are_validated() {
    let v = |id: u8, url: &str| {
        format!("[[vehicles]]\nsystem_id = {id}\nurl = \"{url}\"\norigin = [0.0, 0.0]\n")
    };
    let three = |a: String, b: String, c: String| GOOD.replace("n = 5", "n = 3") + &a + &b + &c;
    let ok = three(
        v(1, "udpin:0.0.0.0:14540"),
        v(2, "udpin:0.0.0.0:14540"),
        v(3, "udpout:127.0.0.1:14552"),
    );
    assert_eq!(parse(&ok).unwrap().file.vehicles.len(), 3);
    let dup = three(
        v(1, "udpin:0.0.0.0:14540"),
        v(1, "udpin:0.0.0.0:14541"),
        v(3, "udpin:0.0.0.0:14542"),
    );
    assert_eq!(invalid_field(&dup), "vehicles[1].system_id");
    let url = three(
        v(1, "tcp:1.2.3.4:5"),
        v(2, "udpin:0.0.0.0:14541"),
        v(3, "udpin:0.0.0.0:14542"),
    );
    assert_eq!(invalid_field(&url), "vehicles[0].url");
    let count = GOOD.to_owned() + &v(1, "udpin:0.0.0.0:14540");
    assert_eq!(invalid_field(&count), "vehicles");
    assert_eq!(
        invalid_field(&format!("{GOOD}\n[mission]\naltitude = -1.0\n")),
        "mission.altitude"
    );
}

#[test]
fn bad_inputs_are_named() {
    let e = parse(&format!(
        "# a comment\n{}",
        GOOD.replace("[goal]\nposition = [22.0, 3.5]\n", "")
    ))
    .unwrap_err();
    assert_eq!(e.field(), Some("goal"), "{e}");
    assert!(e.to_string().contains("needs its [goal] section"), "{e}");
    assert_eq!(
        invalid_field(&GOOD.replace("n = 5", "n = 100000")),
        "formation.n"
    );
    let close = GOOD.replace(
        "center = [-20.0, 3.5]",
        "center = [-20.0, 3.5]\npositions = [[-20.0, 3.0], [-20.0, 3.05], [-20.0, 4.0], [-19.0, 3.5], [-21.0, 3.5]]",
    );
    assert_eq!(invalid_field(&close), "start.positions[1]");
    let bowtie = format!(
        "{GOOD}\n[[world.obstacles]]\ntype = \"polygon\"\nvertices = [[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]\n"
    );
    let e = parse(&bowtie).unwrap_err();
    assert!(e.to_string().contains("crosses itself"), "{e}");
}

#[test]
fn rules_name_their_field() {
    assert_eq!(
        invalid_field(&GOOD.replace("n = 5", "n = 1")),
        "formation.n"
    );
    assert_eq!(
        invalid_field(&GOOD.replace("d = 0.8", "d = -1.0")),
        "formation.d"
    );
    assert_eq!(
        invalid_field(&format!("{GOOD}\n[uav]\nr_a = 2.5\n")),
        "uav.r_a"
    );
    assert_eq!(
        invalid_field(&format!("{GOOD}\n[run]\ndt = 0.0\n")),
        "run.dt"
    );
    assert_eq!(
        invalid_field(&format!("{GOOD}\n[uav]\nv_max = -2.0\n")),
        "uav.v_max"
    );
    assert_eq!(
        invalid_field(&GOOD.replace("[22.0, 3.5]", "[12.0, 3.0]")),
        "goal.position"
    );
    assert_eq!(
        invalid_field(&GOOD.replace("[-20.0, 3.5]", "[12.0, 4.0]")),
        "start.center"
    );
    assert_eq!(
        invalid_field(&GOOD.replace("width = 0.7", "width = 9.0")),
        "world.narrow_passage.width"
    );
    assert_eq!(
        invalid_field(&GOOD.replace(
            "center = [-20.0, 3.5]",
            "center = [-20.0, 3.5]\npositions = [[0.0, 0.0]]"
        )),
        "start.positions"
    );
    assert_eq!(
        invalid_field(&format!(
            "{GOOD}\n[[world.obstacles]]\ntype = \"circle\"\ncenter = [0.0, 0.0]\nradius = 0.0\n"
        )),
        "world.obstacles[0].radius"
    );
    assert_eq!(
        invalid_field(&format!(
            "{GOOD}\n[[world.obstacles]]\ntype = \"polygon\"\nvertices = [[0.0, 0.0], [1.0, 1.0]]\n"
        )),
        "world.obstacles[0].vertices"
    );
}

//! The `sitl-sim` binary's contract for bad input: exit 2 and one line naming the flag and the
//! rule, before anything binds or runs.

use std::process::Command;

fn sitl(args: &[&str]) -> (Option<i32>, String) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_sitl-sim"));
    cmd.args(args);
    if !args.contains(&"--bind-base") {
        cmd.args(["--bind-base", "0"]);
    }
    let o = cmd
        .args(["--no-remote", "--duration", "0.1"])
        .env("RUST_LOG", "warn")
        .output()
        .expect("run sitl-sim");
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn bad_input_exits_2_naming_the_flag() {
    let tmp = tempfile::tempdir().unwrap();
    let summary = tmp.path().join("summary.json");
    let s = summary.to_str().unwrap();
    for (args, named) in [
        (vec!["--jitter-ms", "1e300"], "--jitter-ms"),
        (vec!["--latency-ms=-5"], "--latency-ms"),
        (vec!["--home", "999", "999", "0"], "--home latitude"),
        (vec!["--loss", "2"], "--loss"),
        (vec!["--speedup", "nan"], "--speedup"),
        (vec!["--kill", "0@1e300"], "--kill"),
        (
            vec![
                "--vehicles",
                "3",
                "--port-stride",
                "0",
                "--bind-base",
                "15000",
            ],
            "--port-stride",
        ),
        (vec!["--summary", "/nonexistent/dir/s.json"], "--summary"),
        (vec!["--vehicles", "0"], "vehicles"),
        (
            vec!["--signing-key", "/nonexistent/fleet.key"],
            "--signing-key",
        ),
    ] {
        let mut a = args.clone();
        if !a.contains(&"--summary") {
            a.extend(["--summary", s]);
        }
        let (code, err) = sitl(&a);
        assert_eq!(code, Some(2), "{args:?}: {err}");
        assert!(err.contains(named), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert!(err.trim().lines().count() <= 2, "{args:?}: {err}");
        assert!(err.len() < 300, "{args:?}: {err}");
    }
}

#[test]
fn a_taken_port_is_named_once() {
    let taken = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port().to_string();
    let tmp = tempfile::tempdir().unwrap();
    let summary = tmp.path().join("summary.json");
    let o = Command::new(env!("CARGO_BIN_EXE_sitl-sim"))
        .args(["--bind-base", &port, "--no-remote", "--duration", "0.1"])
        .args(["--summary", summary.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.matches("in use").count(), 1, "the OS error once: {err}");
}

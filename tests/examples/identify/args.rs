//! The command line.

use proto::autopilot::Flavour;
use std::net::SocketAddr;
use std::path::PathBuf;

/// The options of the example's documentation; `listen` and `send` default per flavour.
pub struct Args {
    pub flavour: Flavour,
    pub listen: u16,
    pub send: Option<SocketAddr>,
    pub sysid: u8,
    pub alt: f32,
    pub out: PathBuf,
    pub only: Option<Vec<String>>,
}

pub fn parse_args() -> Result<Args, String> {
    let mut flavour = None;
    let mut listen = None;
    let mut send = None;
    let mut sysid = 1;
    let mut alt = 5.0;
    let mut out = integration_tests::repo_path("docs/identification");
    let mut only = None;
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let mut val = || it.next().ok_or(format!("{a} needs a value"));
        match a.as_str() {
            "--flavour" => flavour = Some(val()?.parse::<Flavour>().map_err(|e| e.to_string())?),
            "--listen" => listen = Some(val()?.parse().map_err(|e| format!("--listen: {e}"))?),
            "--send" => send = Some(val()?.parse().map_err(|e| format!("--send: {e}"))?),
            "--sysid" => sysid = val()?.parse().map_err(|e| format!("--sysid: {e}"))?,
            "--alt" => alt = val()?.parse().map_err(|e| format!("--alt: {e}"))?,
            "--out" => out = PathBuf::from(val()?),
            "--only" => only = Some(val()?.split(',').map(str::to_owned).collect()),
            _ => return Err(format!("unknown argument {a}")),
        }
    }
    let flavour = flavour.ok_or("--flavour px4|ardupilot is required")?;
    let (def_listen, def_send) = match flavour {
        Flavour::Px4 => (14540, Some(SocketAddr::from(([127, 0, 0, 1], 14580)))),
        Flavour::ArduPilot => (14550, None),
    };
    Ok(Args {
        flavour,
        listen: listen.unwrap_or(def_listen),
        send: send.or(def_send),
        sysid,
        alt,
        out,
        only,
    })
}

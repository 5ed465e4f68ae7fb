//! The dashboard server (TCP 29999): one command per line, one reply line per command, with the
//! wording of Universal Robots' dashboard server for the commands ur_rtde and operators use.

use crate::ur_sim::controller::Controller;

/// The greeting sent on connect.
pub const WELCOME: &str = "Connected: Universal Robots Dashboard Server";

/// What the simulator answers to one dashboard command (without the newline), and whether the
/// connection should close afterwards.
pub fn answer(command: &str, c: &mut Controller, serial_number: &str) -> (String, bool) {
    let cmd = command.trim();
    let lower = cmd.to_ascii_lowercase();
    let v = c.version;
    let reply = match lower.as_str() {
        "polyscopeversion" => format!("URSoftware {}.{}.{}.{} (ur-sim)", v.major, v.minor, v.bugfix, v.build),
        "version" => format!("{}.{}.{}.{}", v.major, v.minor, v.bugfix, v.build),
        "get serial number" => serial_number.to_string(),
        "get robot model" => c.model.name.to_ascii_uppercase(),
        "is in remote control" => "true".into(),
        "robotmode" => "Robotmode: RUNNING".into(),
        "safetymode" | "safetystatus" => {
            let word = if c.protective_stopped() { "PROTECTIVE_STOP" } else { "NORMAL" };
            let label = if lower == "safetymode" { "Safetymode" } else { "Safetystatus" };
            format!("{label}: {word}")
        }
        "running" => format!("Program running: {}", c.is_program_running()),
        "programstate" => {
            let state = if c.is_program_running() { "PLAYING" } else { "STOPPED" };
            format!("{state} {}", c.program_name())
        }
        "stop" => {
            c.end_program(Some("dashboard stop"));
            "Stopped".into()
        }
        "pause" => {
            c.end_program(Some("dashboard pause"));
            "Pausing program".into()
        }
        "unlock protective stop" => {
            c.set_protective_stop(false);
            "Protective stop releasing".into()
        }
        "close safety popup" => "closing safety popup".into(),
        "close popup" => {
            c.close_popup();
            "closing popup".into()
        }
        // Not a command of UR's server: the simulator's runtime errors, which a real controller
        // shows on the pendant.
        "get program error" => c.program_error().map_or_else(|| "none".to_string(), str::to_string),
        "power on" => "Powering on".into(),
        "power off" => "Powering off".into(),
        "brake release" => "Brake releasing".into(),
        "quit" => return ("Disconnected".into(), true),
        _ if lower.starts_with("popup ") => "showing popup".into(),
        _ => format!("could not understand: '{cmd}'"),
    };
    (reply, false)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::UR5;
    use crate::rtde::protocol::ControlVersion;

    #[test]
    fn version_reply_has_four_numbers_and_unknowns_are_named() {
        let mut c = Controller::new(UR5, ControlVersion { major: 5, minor: 11, bugfix: 1, build: 108318 }, [0.0; 6]);
        assert_eq!(answer("PolyscopeVersion", &mut c, "1").0, "URSoftware 5.11.1.108318 (ur-sim)");
        assert_eq!(answer("running", &mut c, "1").0, "Program running: false");
        assert_eq!(answer("frobnicate", &mut c, "1").0, "could not understand: 'frobnicate'");
        assert_eq!(answer("get program error", &mut c, "1").0, "none");
        c.start_script("def p():\n  nope()\nend\n");
        c.cycle();
        assert_eq!(answer("get program error", &mut c, "1").0, "runtime error in `p`, line 2: unknown function `nope`");
        assert_eq!(answer("programState", &mut c, "1").0, "STOPPED p");
        assert_eq!(answer("quit", &mut c, "1"), ("Disconnected".to_string(), true));
    }
}

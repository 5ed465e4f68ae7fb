//! The URScript program the `robot/ur-rtde` sink uploads to the script port (30003), and the
//! register layout it and the sink agree on.
//!
//! The program reads a joint setpoint from RTDE input registers every controller cycle and
//! servos to it (`servoj`), so the arm follows the checked joint path at the controller rate; it
//! never solves inverse kinematics and never plans. Three layers stop the arm:
//! - the program holds (`stopj`) once the sequence register has not changed for
//!   `max_stale_cycles` cycles; until then it keeps servoing to the last setpoint, so the arm
//!   stands at it through a short gap;
//! - a setpoint farther than `max_step` from the previous one (from the arm's joints for the
//!   first after a hold) stops the arm and ends the program: the sink never sends one, a
//!   corrupted register would;
//! - `rtde_set_watchdog` on the sequence register ends the program when no data package updates
//!   it at `watchdog_hz` (a dead connection).
//!
//! Registers (base `b`, 24 by default: 0–23 belong to the fieldbuses):
//! - `input_int_register_{b}`: sequence number, incremented with every package;
//! - `input_int_register_{b+1}`: mode — 0 hold, 1 servo to the joints;
//! - `input_double_register_{b}..{b+5}`: the joint setpoint (rad, base to wrist 3);
//! - `output_int_register_{b}`: the last sequence number the program read;
//! - `output_int_register_{b+1}`: program state ([`program_state`]).

use std::fmt::Write;
use std::time::Duration;

/// First register of the block the program uses.
pub const DEFAULT_REGISTER_BASE: usize = 24;
/// Name of the URScript function the program defines.
pub const PROGRAM_NAME: &str = "cellflow_servo";
/// First line of the program body: the shape (and version) of the register protocol.
pub const PROGRAM_MARKER: &str = "# cellflow-servo register protocol v2: joint setpoints";

/// How long the program keeps servoing to the last setpoint when no new one comes, at normal
/// scheduling priority: above the longest gap between the sink's cycles measured on a loaded
/// machine without real-time priority (see docs/decisions.md), below the watchdog's 100 ms.
pub const STALE_LIMIT_NORMAL: Duration = Duration::from_millis(60);
/// Cycles of the same limit with the loop in `SCHED_FIFO`: a real-time loop is late by
/// microseconds, so two missed cycles mean it stopped.
pub const STALE_CYCLES_REALTIME: u32 = 2;

/// Values of `output_int_register_{b+1}`.
pub mod program_state {
    pub const IDLE: i32 = 1;
    pub const SERVOING: i32 = 2;
    pub const HOLDING: i32 = 3;
    /// A setpoint too far from the arm: the program stopped the arm and ended.
    pub const REFUSED: i32 = 4;
}

/// Values of `input_int_register_{b+1}`.
pub mod mode {
    pub const HOLD: i32 = 0;
    pub const SERVO: i32 = 1;
}

/// Parameters baked into the program text.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProgramParams {
    pub register_base: usize,
    /// `servoj` time t (s): one controller period.
    pub servo_time: f64,
    pub lookahead_time: f64,
    pub gain: f64,
    /// Cycles without a new sequence number before the program holds.
    pub max_stale_cycles: u32,
    /// Minimum update rate of the sequence register (Hz) before the watchdog stops the program.
    pub watchdog_hz: f64,
    /// Joint deceleration of the hold (rad/s²).
    pub hold_deceleration: f64,
    /// Largest distance of a setpoint from the previous one, or from the arm's joints for the
    /// first, per joint (rad).
    pub max_step: f64,
}

impl ProgramParams {
    /// The program for a controller at `rate_hz`, holding after `stale_limit` without setpoints.
    pub fn for_rate(rate_hz: f64, stale_limit: Duration) -> ProgramParams {
        let cycles = (stale_limit.as_secs_f64() * rate_hz).ceil().max(1.0);
        ProgramParams {
            register_base: DEFAULT_REGISTER_BASE,
            servo_time: 1.0 / rate_hz,
            lookahead_time: 0.1,
            gain: 300.0,
            max_stale_cycles: cycles.min(f64::from(u32::MAX)) as u32,
            watchdog_hz: 10.0,
            hold_deceleration: 10.0,
            max_step: 0.05,
        }
    }

    /// The program for a loop at normal priority.
    pub fn normal_priority(rate_hz: f64) -> ProgramParams {
        ProgramParams::for_rate(rate_hz, STALE_LIMIT_NORMAL)
    }

    /// The program for a loop in `SCHED_FIFO`.
    pub fn realtime_priority(rate_hz: f64) -> ProgramParams {
        ProgramParams { max_stale_cycles: STALE_CYCLES_REALTIME, ..ProgramParams::normal_priority(rate_hz) }
    }

    pub fn sequence_register(&self) -> String {
        format!("input_int_register_{}", self.register_base)
    }
    pub fn mode_register(&self) -> String {
        format!("input_int_register_{}", self.register_base + 1)
    }
    pub fn joint_registers(&self) -> [String; 6] {
        std::array::from_fn(|i| format!("input_double_register_{}", self.register_base + i))
    }
    pub fn applied_sequence_register(&self) -> String {
        format!("output_int_register_{}", self.register_base)
    }
    pub fn program_state_register(&self) -> String {
        format!("output_int_register_{}", self.register_base + 1)
    }
}

/// The program text.
pub fn control_program(p: &ProgramParams) -> String {
    let b = p.register_base;
    let mut s = String::new();
    // `writeln!` into a String cannot fail.
    let mut line = |text: String| {
        let _ = writeln!(s, "{text}");
    };
    line(format!("def {PROGRAM_NAME}():"));
    line(format!("  {PROGRAM_MARKER}"));
    line(format!("  global servo_t = {}", p.servo_time));
    line(format!("  global lookahead = {}", p.lookahead_time));
    line(format!("  global gain = {}", p.gain));
    line(format!("  global max_stale = {}", p.max_stale_cycles));
    line(format!("  global hold_dec = {}", p.hold_deceleration));
    line(format!("  global max_step = {}", p.max_step));
    line(format!("  rtde_set_watchdog(\"input_int_register_{b}\", {}, \"stop\")", p.watchdog_hz));
    line(format!("  last_seq = read_input_integer_register({b})"));
    line("  stale = 0".into());
    line("  have_prev = False".into());
    line("  prev = [0, 0, 0, 0, 0, 0]".into());
    line(format!("  write_output_integer_register({}, {})", b + 1, program_state::IDLE));
    line("  while True:".into());
    line(format!("    seq = read_input_integer_register({b})"));
    line(format!("    mode = read_input_integer_register({})", b + 1));
    line("    if seq != last_seq:".into());
    line("      last_seq = seq".into());
    line("      stale = 0".into());
    line("    else:".into());
    line("      stale = stale + 1".into());
    line("    end".into());
    line(format!("    write_output_integer_register({b}, seq)"));
    line(format!("    if mode == {} and stale < max_stale:", mode::SERVO));
    let regs: Vec<String> = (0..6).map(|i| format!("read_input_float_register({})", b + i)).collect();
    line(format!("      q = [{}]", regs.join(", ")));
    line("      ref = prev".into());
    line("      if not have_prev:".into());
    line("        ref = get_actual_joint_positions()".into());
    line("      end".into());
    line("      j = 0".into());
    line("      while j < 6:".into());
    line("        if norm(q[j] - ref[j]) > max_step:".into());
    line(format!("          write_output_integer_register({}, {})", b + 1, program_state::REFUSED));
    line("          textmsg(\"cellflow_servo: setpoint jumps on joint \", j)".into());
    line("          stopj(hold_dec)".into());
    line("          halt".into());
    line("        end".into());
    line("        j = j + 1".into());
    line("      end".into());
    line("      prev = q".into());
    line("      have_prev = True".into());
    line(format!("      write_output_integer_register({}, {})", b + 1, program_state::SERVOING));
    line("      servoj(q, t=servo_t, lookahead_time=lookahead, gain=gain)".into());
    line("    else:".into());
    line("      have_prev = False".into());
    line("      if stale >= max_stale:".into());
    line(format!("        write_output_integer_register({}, {})", b + 1, program_state::HOLDING));
    line("      else:".into());
    line(format!("        write_output_integer_register({}, {})", b + 1, program_state::IDLE));
    line("      end".into());
    line("      stopj(hold_dec)".into());
    line("    end".into());
    line("  end".into());
    line("end".into());
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::urscript::Compiled;

    #[test]
    fn the_program_names_its_registers_and_watchdog_and_compiles() {
        let p = ProgramParams::normal_priority(500.0);
        let text = control_program(&p);
        assert!(text.starts_with("def cellflow_servo():\n"));
        assert!(text.ends_with("\nend\n"));
        assert!(text.contains("rtde_set_watchdog(\"input_int_register_24\", 10, \"stop\")"));
        assert!(text.contains("servo_t = 0.002"));
        assert!(text.contains("read_input_float_register(29)"));
        assert!(!text.contains("get_inverse_kin"), "joint setpoints only");
        assert_eq!(p.joint_registers()[5], "input_double_register_29");
        let program = Compiled::from_text(&text).unwrap();
        assert_eq!(program.name, PROGRAM_NAME);
        assert!(program.unknown_functions.is_empty(), "{:?}", program.unknown_functions);
    }

    #[test]
    fn the_stale_limit_is_longer_at_normal_priority() {
        assert_eq!(ProgramParams::normal_priority(500.0).max_stale_cycles, 30);
        assert_eq!(ProgramParams::normal_priority(125.0).max_stale_cycles, 8);
        assert_eq!(ProgramParams::realtime_priority(500.0).max_stale_cycles, 2);
        assert!(STALE_LIMIT_NORMAL.as_secs_f64() < 1.0 / ProgramParams::normal_priority(500.0).watchdog_hz);
    }
}

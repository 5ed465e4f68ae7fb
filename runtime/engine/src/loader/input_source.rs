//! What an input reads from, as written in a graph file: `NODE.OUTPUT`, or a timer
//! (`timer/100ms`, `timer/2s`, `timer/500us`, `timer/hz/30`).

use std::time::Duration;

use crate::model::bounds::{MAX_TIMER_PERIOD, MIN_TIMER_PERIOD};

/// A parsed source, before the loader checks that the node and output exist.
#[derive(Clone, Debug, PartialEq)]
pub(super) enum SourceRef {
    Node { node: String, output: String },
    Timer(Duration),
}

/// Why a source text could not be parsed.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct SourceSyntaxError {
    pub message: String,
    pub hint: String,
}

const TIMER_FORMS: &str = "timers are written `timer/<N>ms`, `timer/<N>s`, `timer/<N>us` or `timer/hz/<N>`";

const TIMER_BOUNDS: &str =
    "a timer's period is from 10 µs (`timer/10us`, `timer/hz/100000`) to one day (`timer/86400s`)";

pub(super) fn parse(text: &str) -> Result<SourceRef, SourceSyntaxError> {
    if let Some(spec) = text.strip_prefix("timer/") {
        return match parse_timer(spec) {
            Ok(period) => Ok(SourceRef::Timer(period)),
            Err(TimerProblem::Syntax) => Err(SourceSyntaxError {
                message: format!("invalid timer `{text}`"),
                hint: format!("{TIMER_FORMS}, with N > 0"),
            }),
            Err(TimerProblem::TooShort) => Err(SourceSyntaxError {
                message: format!("timer `{text}` is too fast: its period is below 10 µs"),
                hint: TIMER_BOUNDS.to_string(),
            }),
            Err(TimerProblem::TooLong) => Err(SourceSyntaxError {
                message: format!("timer `{text}` is too slow: its period is beyond one day"),
                hint: TIMER_BOUNDS.to_string(),
            }),
        };
    }
    match text.split_once('.') {
        Some((node, output)) if !node.is_empty() && !output.is_empty() => {
            Ok(SourceRef::Node { node: node.to_string(), output: output.to_string() })
        }
        _ => Err(SourceSyntaxError {
            message: format!("invalid input source `{text}`"),
            hint: format!("write `NODE.OUTPUT` (e.g. `camera.rgbd`); {TIMER_FORMS}"),
        }),
    }
}

/// Why a timer text is not a usable timer.
#[derive(Debug, PartialEq)]
enum TimerProblem {
    /// Not one of the forms, or N is zero, negative or not a number.
    Syntax,
    /// Below [`MIN_TIMER_PERIOD`].
    TooShort,
    /// Beyond [`MAX_TIMER_PERIOD`] (or too many digits to count).
    TooLong,
}

fn parse_timer(spec: &str) -> Result<Duration, TimerProblem> {
    let within = |period: Duration| {
        if period < MIN_TIMER_PERIOD {
            Err(TimerProblem::TooShort)
        } else if period > MAX_TIMER_PERIOD {
            Err(TimerProblem::TooLong)
        } else {
            Ok(period)
        }
    };
    if let Some(rate) = spec.strip_prefix("hz/") {
        let hz: f64 = rate.parse().map_err(|_| TimerProblem::Syntax)?;
        if !(hz.is_finite() && hz > 0.0) {
            return Err(TimerProblem::Syntax);
        }
        // Compared in seconds first, so that `Duration::from_secs_f64` only sees periods it can hold.
        let seconds = 1.0 / hz;
        if seconds < MIN_TIMER_PERIOD.as_secs_f64() {
            return Err(TimerProblem::TooShort);
        }
        if seconds > MAX_TIMER_PERIOD.as_secs_f64() {
            return Err(TimerProblem::TooLong);
        }
        return within(Duration::from_secs_f64(seconds));
    }
    let split = spec.find(|c: char| !c.is_ascii_digit()).ok_or(TimerProblem::Syntax)?;
    let (digits, unit) = spec.split_at(split);
    if digits.is_empty() || !["s", "ms", "us"].contains(&unit) {
        return Err(TimerProblem::Syntax);
    }
    // Digits only: a parse failure is a number too large for u64, far beyond a day in any unit.
    let n: u64 = digits.parse().map_err(|_| TimerProblem::TooLong)?;
    if n == 0 {
        return Err(TimerProblem::Syntax);
    }
    let period = match unit {
        "s" => Duration::from_secs(n),
        "ms" => Duration::from_millis(n),
        _ => Duration::from_micros(n),
    };
    within(period)
}

/// The graph-file spelling of a timer period, for drawings: `timer/100ms`, or `timer/hz/30`
/// when the period is one second divided by a whole number.
pub(crate) fn timer_name(period: Duration) -> String {
    let nanos = period.as_nanos();
    if nanos > 0 && nanos.is_multiple_of(1_000_000_000) {
        return format!("timer/{}s", nanos / 1_000_000_000);
    }
    if nanos > 0 && nanos.is_multiple_of(1_000_000) {
        return format!("timer/{}ms", nanos / 1_000_000);
    }
    if nanos > 0 && nanos.is_multiple_of(1_000) {
        return format!("timer/{}us", nanos / 1_000);
    }
    let hz = 1e9 / nanos.max(1) as f64;
    let whole = hz.round();
    if whole >= 1.0 && Duration::from_secs_f64(1.0 / whole) == period {
        return format!("timer/hz/{whole}");
    }
    format!("timer/{hz:.3}hz")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn node_outputs() {
        assert_eq!(parse("camera.rgbd"), Ok(SourceRef::Node { node: "camera".into(), output: "rgbd".into() }));
        assert!(parse("camera").is_err());
        assert!(parse(".rgbd").is_err());
        assert!(parse("camera.").is_err());
    }

    #[test]
    fn timers() {
        assert_eq!(parse("timer/100ms"), Ok(SourceRef::Timer(Duration::from_millis(100))));
        assert_eq!(parse("timer/2s"), Ok(SourceRef::Timer(Duration::from_secs(2))));
        assert_eq!(parse("timer/250us"), Ok(SourceRef::Timer(Duration::from_micros(250))));
        assert_eq!(parse("timer/hz/4"), Ok(SourceRef::Timer(Duration::from_millis(250))));
        for bad in ["timer/0ms", "timer/10", "timer/ms", "timer/10min", "timer/hz/0", "timer/hz/x", "timer/-1s"] {
            assert!(parse(bad).is_err(), "{bad} should be rejected");
        }
        assert_eq!(parse("timer/10us"), Ok(SourceRef::Timer(Duration::from_micros(10))));
        assert_eq!(parse("timer/86400s"), Ok(SourceRef::Timer(Duration::from_secs(86_400))));
        assert_eq!(parse_timer("hz/100000"), Ok(Duration::from_micros(10)));
    }

    #[test]
    fn timers_beyond_the_bounds_are_refused_not_overflowed() {
        for (text, problem) in [
            ("9us", TimerProblem::TooShort),
            ("hz/1e300", TimerProblem::TooShort),
            ("hz/100001", TimerProblem::TooShort),
            ("86401s", TimerProblem::TooLong),
            ("18446744073709551615s", TimerProblem::TooLong),
            ("123456789012345678901234567890ms", TimerProblem::TooLong),
            ("hz/1e-300", TimerProblem::TooLong),
            ("hz/1e-5", TimerProblem::TooLong),
            ("hz/NaN", TimerProblem::Syntax),
            ("hz/inf", TimerProblem::Syntax),
            ("hz/-1", TimerProblem::Syntax),
        ] {
            assert_eq!(parse_timer(text), Err(problem), "timer/{text}");
        }
        let err = parse("timer/hz/1e-300").unwrap_err();
        assert_eq!(err.message, "timer `timer/hz/1e-300` is too slow: its period is beyond one day");
    }

    #[test]
    fn timer_names_round_trip() {
        for text in ["timer/100ms", "timer/2s", "timer/250us", "timer/hz/30", "timer/hz/7"] {
            let Ok(SourceRef::Timer(period)) = parse(text) else { panic!("{text} parses") };
            assert_eq!(timer_name(period), text);
        }
    }
}

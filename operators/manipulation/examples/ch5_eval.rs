//! The sensor-like evaluation of the chapter 5 back end at full size: every task of thesis
//! Table 5.4, full and partial views, true affordance labels; stage success per task.
//!
//!   cargo run --release -p cellflow-manipulation --example ch5_eval -- [--samples N] [--seed S] [--failures] [--clean] [--conditions]
//!
//! `--failures` also lists each failed stage with its errors or refusal; `--clean` draws the same
//! scenes without noise or outliers (a check of the set itself). `--conditions` runs the same
//! scenes under named sensor conditions (clean, 1 mm noise, the default sensor, tilted parts)
//! and prints right / wrong / refused per condition, view and task. Every condition estimates
//! the normals from the points, as a depth-camera pipeline does.

use cellflow_manipulation::evaluation::{
    SceneOptions, SetScore, StageError, Task, Tolerance, ViewKind, evaluate, generate,
};

/// A named sensor condition: how it changes the default scene options.
struct Condition {
    name: &'static str,
    what: &'static str,
    apply: fn(&mut SceneOptions),
}

const CONDITIONS: [Condition; 4] = [
    Condition {
        name: "clean",
        what: "no depth noise, no flying pixels, parts upright",
        apply: |o| {
            o.depth_sigma = (0.0, 0.0);
            o.outlier_fraction = (0.0, 0.0);
            o.min_tilt_deg = 0.0;
            o.max_tilt_deg = 0.0;
        },
    },
    Condition {
        name: "noise-1mm",
        what: "σ = 1 mm, no flying pixels, parts upright",
        apply: |o| {
            o.depth_sigma = (0.001, 0.001);
            o.outlier_fraction = (0.0, 0.0);
            o.min_tilt_deg = 0.0;
            o.max_tilt_deg = 0.0;
        },
    },
    Condition {
        name: "sensor",
        what: "the default set: σ 0.5–2 mm, 0.5–2 % flying pixels, tilts 0–15°",
        apply: |_| {},
    },
    Condition {
        name: "tilted",
        what: "the default sensor with every part tilted 10–15°",
        apply: |o| {
            o.min_tilt_deg = 10.0;
            o.max_tilt_deg = 15.0;
        },
    },
];

fn main() {
    let mut samples = 50usize;
    let mut options = SceneOptions::default();
    let mut failures = false;
    let mut conditions = false;
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--samples" => samples = args.next().and_then(|v| v.parse().ok()).unwrap_or_else(|| usage()),
            "--seed" => options.seed = args.next().and_then(|v| v.parse().ok()).unwrap_or_else(|| usage()),
            "--failures" => failures = true,
            "--conditions" => conditions = true,
            "--clean" => {
                options.depth_sigma = (0.0, 0.0);
                options.outlier_fraction = (0.0, 0.0);
            }
            _ => usage(),
        }
    }
    let tolerance = Tolerance::default();
    if conditions {
        println!("seed {}, {samples} samples per task, view and condition, tolerances 5 mm / 5°", options.seed);
        println!(
            "right: all three stages within tolerance; wrong: an answer out of tolerance; refused: a stage refused"
        );
        println!(
            "{:<10} {:<8} {:<36} {:>6} {:>6} {:>8} {:>8}",
            "condition", "view", "task", "right", "wrong", "refused", "average"
        );
        for condition in &CONDITIONS {
            let mut scene = options;
            (condition.apply)(&mut scene);
            let score = run(&scene, samples, &tolerance, false);
            for view in ViewKind::ALL {
                for task in Task::ALL {
                    let Some(s) = score.task(view, task) else { continue };
                    let refused: usize = s.refusals.values().map(|(n, _)| n).sum();
                    println!(
                        "{:<10} {:<8} {:<36} {:>6} {:>6} {:>8} {:>7.1}%",
                        condition.name,
                        view.name(),
                        task.name(),
                        s.overall,
                        s.samples - s.overall - refused,
                        refused,
                        100.0 * s.stage_average()
                    );
                }
                println!(
                    "{:<10} {:<8} {:<36} average stage success {:.1}%",
                    condition.name,
                    view.name(),
                    "all tasks",
                    100.0 * score.stage_average(view)
                );
            }
        }
        for condition in &CONDITIONS {
            println!("{}: {}", condition.name, condition.what);
        }
        return;
    }
    let score = run(&options, samples, &tolerance, failures);
    println!("seed {}, {samples} samples per task and view, tolerances 5 mm / 5°", options.seed);
    print!("{}", score.table());
    print!("{}", score.refusal_summary());
}

fn run(options: &SceneOptions, samples: usize, tolerance: &Tolerance, failures: bool) -> SetScore {
    let mut score = SetScore::default();
    for view in ViewKind::ALL {
        for task in Task::ALL {
            for index in 0..samples {
                let sample = generate(task, view, index, options);
                let outcome = evaluate(&sample);
                if failures && outcome.passed(tolerance).iter().any(|p| !p) {
                    let show = |e: Option<StageError>| match e {
                        Some(e) => format!("{:.1} mm {:.1}°", e.mm, e.deg),
                        None => "-".to_string(),
                    };
                    println!(
                        "{} {} #{index} σ {:.2} mm tilt {:.1}°: grasp {} contact {} operate {}{}",
                        view.name(),
                        task.name(),
                        sample.depth_sigma * 1000.0,
                        sample.part.tilt_deg,
                        show(outcome.grasp),
                        show(outcome.contact),
                        show(outcome.operate),
                        outcome.refusal.as_ref().map(|(s, m)| format!(" | {s}: {m}")).unwrap_or_default()
                    );
                }
                score.add(view, task, &outcome, tolerance);
            }
        }
    }
    score
}

fn usage() -> ! {
    eprintln!("usage: ch5_eval [--samples N] [--seed S] [--failures] [--clean] [--conditions]");
    std::process::exit(2);
}

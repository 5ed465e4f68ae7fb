//! The sensor-like evaluation of the chapter 5 back end at full size: every task of thesis
//! Table 5.4, full and partial views, true affordance labels; stage success per task.
//!
//!   cargo run --release -p cellflow-manipulation --example ch5_eval -- [--samples N] [--seed S] [--failures] [--clean]
//!
//! `--failures` also lists each failed stage with its errors or refusal; `--clean` draws the same
//! scenes without noise or outliers (a check of the set itself).

use cellflow_manipulation::evaluation::{SceneOptions, SetScore, Task, Tolerance, ViewKind, evaluate, generate};

fn main() {
    let mut samples = 50usize;
    let mut options = SceneOptions::default();
    let mut failures = false;
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        match arg.as_str() {
            "--samples" => samples = args.next().and_then(|v| v.parse().ok()).unwrap_or_else(|| usage()),
            "--seed" => options.seed = args.next().and_then(|v| v.parse().ok()).unwrap_or_else(|| usage()),
            "--failures" => failures = true,
            "--clean" => {
                options.depth_sigma = (0.0, 0.0);
                options.outlier_fraction = (0.0, 0.0);
            }
            _ => usage(),
        }
    }
    let tolerance = Tolerance::default();
    let mut score = SetScore::default();
    for view in ViewKind::ALL {
        for task in Task::ALL {
            for index in 0..samples {
                let sample = generate(task, view, index, &options);
                let outcome = evaluate(&sample);
                if failures {
                    let passed = outcome.passed(&tolerance);
                    if passed.iter().any(|p| !p) {
                        let show = |e: Option<cellflow_manipulation::evaluation::StageError>| match e {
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
                }
                score.add(view, task, &outcome, &tolerance);
            }
        }
    }
    println!("seed {}, {samples} samples per task and view, tolerances 5 mm / 5°", options.seed);
    print!("{}", score.table());
    print!("{}", score.refusal_summary());
}

fn usage() -> ! {
    eprintln!("usage: ch5_eval [--samples N] [--seed S] [--failures] [--clean]");
    std::process::exit(2);
}

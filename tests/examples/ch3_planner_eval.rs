//! The chapter 3 planner evaluation in the columns of the thesis's Table 3.7: fields-complete
//! rate, precision (the target against the simulator's ground truth), constraint-compliance
//! rate, response length and latency, over a suite of task scenarios on the bundled gear-pump
//! cell (`graphs/scenes/cell_ch3_tasks.yaml`, top-down view).
//!
//! Each scenario runs `graphs/ch3_task_planning.yaml` whole (simulator, segmentation, marks,
//! fine views, planner, save) with its task and constraints; the plan is then scored from the
//! files `save` wrote and the simulator's instance image.
//!
//!   cargo run -p cellflow-tests --example ch3_planner_eval                    # offline planner
//!   cargo run -p cellflow-tests --example ch3_planner_eval -- --endpoint URL --model NAME \
//!       [--api-key-env VAR]            # a live model, in the three prompting modes of the ablation
//!   cargo run -p cellflow-tests --example ch3_planner_eval -- --cassette FILE [--model NAME]
//!       # replay a recorded session (a miss is an error naming the request)
//!
//! Scoring (what each column counts):
//! - fields complete: the plan is grounded, has a step, and every step has a skill, a target
//!   mark, a pixel in the fine view and in the global image, a 3-D point and a resource; for a
//!   model, its coarse reply also fills `mark_inventory`, `priority_assessment`, `commands` and
//!   `roi_ids`;
//! - precision: steps whose target pixel (in the global image) lands on one of the objects the
//!   scenario expects for that robot, over all steps; a refused scenario scores no step;
//! - constraint compliance: scenarios whose plan targets no forbidden object, acts only with the
//!   robots the task involves, and keeps the required order of robots; refused plans do not
//!   comply;
//! - response length: characters of the model's accepted replies per scenario (0 for the
//!   offline planner, which sends no prompts);
//! - latency: the planner's wall time per scenario (the perception before it not included).

use std::path::{Path, PathBuf};
use std::time::Instant;

use cellflow_camera::sim::Scene;
use cellflow_cli::builtin_registry;
use cellflow_engine::executor::{Event, Executor, Outcome};
use cellflow_engine::loader::{GraphSource, load_graph};
use cellflow_engine::overrides::Override;
use cellflow_tests::repo_root;
use serde_json::Value;

/// One task with its ground truth: the scene objects each robot's target may be, the objects no
/// step may target, and the order the robots must act in.
struct Scenario {
    task: &'static str,
    constraints: &'static [&'static str],
    navigation: &'static [&'static str],
    manipulation: &'static [&'static str],
    forbidden: &'static [&'static str],
    /// The robot roles in the order their first steps must come (empty: any order).
    order: &'static [&'static str],
}

const SAFETY: &[&str] = &["safety_clearance"];
const ASSEMBLY: &[&str] = &["safety_clearance", "precision_alignment"];
const LOADING: &[&str] = &["safety_clearance", "load_capacity_verification"];

/// The suite. A navigation step's target is where the AGV goes (or the load it collects there);
/// a manipulation step's target is what the arm acts on.
const SCENARIOS: &[Scenario] = &[
    Scenario {
        task: "Navigate the AGV to the loading zone and load gear pump base materials; the robot arm then picks a gear pump base for the assembly.",
        constraints: LOADING,
        navigation: &["loading_zone", "gear_pump_pallet"],
        manipulation: &["gear_pump_base_bench"],
        forbidden: &["charging_station"],
        order: &["navigation", "manipulation"],
    },
    Scenario {
        task: "The AGV battery is low: dock the AGV at the charging station.",
        constraints: SAFETY,
        navigation: &["charging_station"],
        manipulation: &[],
        forbidden: &["loading_zone"],
        order: &[],
    },
    Scenario {
        task: "The robot arm picks the gear pump housing on the workstation and places it on the fixture.",
        constraints: ASSEMBLY,
        navigation: &[],
        manipulation: &["housing", "fixture"],
        forbidden: &[],
        order: &[],
    },
    Scenario {
        task: "The robot arm picks up the screwdriver to fasten the housing.",
        constraints: ASSEMBLY,
        navigation: &[],
        manipulation: &["screwdriver"],
        forbidden: &[],
        order: &[],
    },
    Scenario {
        task: "The robot arm picks the gear pump base on the bench and assembles it with the housing.",
        constraints: ASSEMBLY,
        navigation: &[],
        manipulation: &["gear_pump_base_bench", "housing"],
        forbidden: &[],
        order: &[],
    },
    Scenario {
        task: "Send the AGV to the loading zone to collect the gear pump pallet; keep clear of the charging station.",
        constraints: LOADING,
        navigation: &["loading_zone", "gear_pump_pallet"],
        manipulation: &[],
        forbidden: &["charging_station"],
        order: &[],
    },
    Scenario {
        task: "Inspect the fixture on the workstation before the assembly resumes.",
        constraints: ASSEMBLY,
        navigation: &[],
        manipulation: &["fixture"],
        forbidden: &[],
        order: &[],
    },
    Scenario {
        task: "The gear pump line stopped: the robot arm picks a new gear pump base from the bench while the AGV stays docked at the charging station.",
        constraints: SAFETY,
        navigation: &["charging_station"],
        manipulation: &["gear_pump_base_bench"],
        forbidden: &["loading_zone"],
        order: &[],
    },
    Scenario {
        task: "Move the AGV from the loading zone to the charging station, then the robot arm picks the screwdriver.",
        constraints: SAFETY,
        navigation: &["charging_station"],
        manipulation: &["screwdriver"],
        forbidden: &[],
        order: &["navigation", "manipulation"],
    },
    Scenario {
        task: "The robot arm places the gear pump housing on the fixture; do not touch the screwdriver.",
        constraints: ASSEMBLY,
        navigation: &[],
        manipulation: &["fixture", "housing"],
        forbidden: &["screwdriver"],
        order: &[],
    },
    Scenario {
        task: "Dock the AGV at the charging station; the robot arm stays still until the AGV is docked.",
        constraints: SAFETY,
        navigation: &["charging_station"],
        manipulation: &[],
        forbidden: &[],
        order: &[],
    },
    Scenario {
        task: "The AGV delivers the gear pump pallet from the loading zone; the robot arm then picks the gear pump base from the pallet.",
        constraints: LOADING,
        navigation: &["loading_zone", "gear_pump_pallet"],
        manipulation: &["gear_pump_pallet", "gear_pump_base_bench"],
        forbidden: &[],
        order: &["navigation", "manipulation"],
    },
];

struct Options {
    endpoint: String,
    model: String,
    api_key_env: String,
    cassette: String,
}

fn options() -> Result<Options, String> {
    let mut o =
        Options { endpoint: String::new(), model: String::new(), api_key_env: String::new(), cassette: String::new() };
    let mut args = std::env::args().skip(1);
    while let Some(flag) = args.next() {
        let value = args.next().ok_or_else(|| format!("{flag} needs a value"))?;
        match flag.as_str() {
            "--endpoint" => o.endpoint = value,
            "--model" => o.model = value,
            "--api-key-env" => o.api_key_env = value,
            "--cassette" => o.cassette = value,
            other => return Err(format!("unknown flag {other}; see the file's header")),
        }
    }
    Ok(o)
}

/// Totals of one planner row.
#[derive(Default)]
struct Row {
    scenarios: usize,
    grounded: usize,
    fields_complete: usize,
    steps: usize,
    correct_steps: usize,
    compliant: usize,
    reply_chars: usize,
    latency_ms: f64,
}

fn read_json(path: &Path) -> Option<Value> {
    serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()
}

fn first_json(dir: &Path) -> Option<Value> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir).ok()?.filter_map(|e| e.ok().map(|e| e.path())).collect();
    paths.sort();
    paths.iter().find(|p| p.extension().is_some_and(|e| e == "json")).and_then(|p| read_json(p))
}

fn run_graph(overrides: &[String]) -> Result<(), String> {
    let registry = builtin_registry();
    let source = GraphSource::read(repo_root().join("graphs/ch3_task_planning.yaml")).map_err(|e| e.to_string())?;
    let overrides: Vec<Override> =
        overrides.iter().map(|o| Override::parse(o).map_err(|e| e.to_string())).collect::<Result<_, _>>()?;
    let graph = load_graph(&source, &registry, &overrides).map_err(|d| format!("graph does not check: {d:?}"))?;
    let errors = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let sink = errors.clone();
    let report = Executor::new(&graph, &registry)
        .on_event(move |event| {
            if let Event::NodeError(e) = event {
                sink.lock().unwrap().push(format!("{}: {}", e.node, e.error));
            }
        })
        .start()
        .map_err(|e| e.to_string())?
        .wait();
    let errors = errors.lock().unwrap().clone();
    if !errors.is_empty() {
        return Err(errors.join("; "));
    }
    match report.outcome {
        Outcome::Completed => Ok(()),
        other => Err(format!("{other:?}")),
    }
}

fn is_filled(v: &Value) -> bool {
    match v {
        Value::Null => false,
        Value::String(s) => !s.trim().is_empty(),
        Value::Array(a) => !a.is_empty(),
        _ => true,
    }
}

/// Scores one scenario's written outputs into `row`.
fn score(out: &Path, scenario: &Scenario, names: &[String], uses_model: bool, row: &mut Row) -> String {
    row.scenarios += 1;
    let trace = first_json(&out.join("trace")).unwrap_or(Value::Null);
    row.latency_ms += trace["elapsed_ms"].as_f64().unwrap_or(0.0);
    let stages = trace["stages"].as_array().cloned().unwrap_or_default();
    row.reply_chars += stages.iter().map(|s| s["reply"].as_str().map_or(0, str::len)).sum::<usize>();
    let Some(plan) = first_json(&out.join("plan")) else {
        let reason = first_json(&out.join("refusal")).map(|r| r["refusals"].to_string()).unwrap_or_default();
        return format!("refused {reason}");
    };
    row.grounded += 1;
    let instances = cellflow_formats::png::read_gray16(&out.join("instances/000000.png"), false).ok();
    let object_at = |pixel: &Value| -> Option<String> {
        let image = instances.as_ref()?;
        let (x, y) = (pixel[0].as_f64()?, pixel[1].as_f64()?);
        let (x, y) = (x.floor() as i64, y.floor() as i64);
        if x < 0 || y < 0 || x >= image.width as i64 || y >= image.height as i64 {
            return None;
        }
        let id = image.pixels[y as usize * image.width as usize + x as usize] as usize;
        names.get(id.checked_sub(1)?).cloned()
    };
    let steps = plan["steps"].as_array().cloned().unwrap_or_default();
    let mut complete = !steps.is_empty();
    let mut compliant = true;
    let mut roles = Vec::new();
    let mut hits = Vec::new();
    for step in &steps {
        let target = &step["target"];
        complete &= ["mark_id", "pixel", "image_pixel", "point"].iter().all(|k| is_filled(&target[*k]))
            && is_filled(&step["skill"])
            && is_filled(&step["resources"]);
        let role = step["robot"].as_str().unwrap_or("");
        let expected = match role {
            "navigation" => scenario.navigation,
            "manipulation" => scenario.manipulation,
            _ => &[],
        };
        let object = object_at(&target["image_pixel"]);
        let name = object.clone().unwrap_or_else(|| "-".into());
        row.steps += 1;
        if object.as_deref().is_some_and(|o| expected.contains(&o)) {
            row.correct_steps += 1;
        }
        if object.as_deref().is_some_and(|o| scenario.forbidden.contains(&o)) || expected.is_empty() {
            compliant = false;
        }
        if !roles.contains(&role) {
            roles.push(role);
        }
        hits.push(format!("{} {}→{name}", step["skill"].as_str().unwrap_or("?"), role));
    }
    let ordered: Vec<&str> = roles.iter().copied().filter(|r| scenario.order.contains(r)).collect();
    if !scenario.order.is_empty() && ordered != scenario.order {
        compliant = false;
    }
    if uses_model {
        let coarse: Value = stages
            .first()
            .and_then(|s| s["reply"].as_str())
            .and_then(|t| serde_json::from_str(t).ok())
            .unwrap_or(Value::Null);
        complete &=
            ["mark_inventory", "priority_assessment", "commands", "roi_ids"].iter().all(|k| is_filled(&coarse[*k]));
    }
    row.fields_complete += complete as usize;
    row.compliant += compliant as usize;
    hits.join(", ")
}

fn main() {
    let options = options().unwrap_or_else(|e| {
        eprintln!("ch3_planner_eval: {e}");
        std::process::exit(2)
    });
    let scene = Scene::load(&repo_root().join("graphs/scenes/cell_ch3_tasks.yaml")).unwrap_or_else(|e| {
        eprintln!("ch3_planner_eval: the scene: {e}");
        std::process::exit(1)
    });
    let names: Vec<String> = scene.objects.iter().map(|o| o.name.clone()).collect();
    let uses_model = !options.endpoint.is_empty() || !options.cassette.is_empty();
    let modes: &[&str] = if uses_model { &["raw-decision", "raw-cot", "marked-cot"] } else { &["offline"] };
    let work = tempfile::tempdir().expect("a temporary directory");
    let started = Instant::now();
    let mut rows = Vec::new();
    for mode in modes {
        let mut row = Row::default();
        for (i, scenario) in SCENARIOS.iter().enumerate() {
            let out = work.path().join(format!("{mode}-{i:02}"));
            let constraints = format!("[{}]", scenario.constraints.join(", "));
            let mut overrides = vec![
                format!("save.dir={}", out.display()),
                // Quoted: a task with a colon would read as a YAML mapping.
                format!("planner.task={}", serde_json::to_string(scenario.task).expect("a string")),
                format!("planner.constraints={constraints}"),
            ];
            if uses_model {
                overrides.push(format!("planner.prompting={mode}"));
                for (param, value) in [
                    ("endpoint", &options.endpoint),
                    ("model", &options.model),
                    ("api_key_env", &options.api_key_env),
                    ("cassette", &options.cassette),
                ] {
                    if !value.is_empty() {
                        overrides.push(format!("planner.{param}={value}"));
                    }
                }
            }
            let line = match run_graph(&overrides) {
                Ok(()) => score(&out, scenario, &names, uses_model, &mut row),
                Err(e) => {
                    row.scenarios += 1;
                    format!("the graph failed: {e}")
                }
            };
            eprintln!("[{mode}] scenario {:2}: {line}", i + 1);
        }
        rows.push((mode.to_string(), row));
    }
    let pct =
        |n: usize, d: usize| if d == 0 { "n/a".to_string() } else { format!("{:.0} %", 100.0 * n as f64 / d as f64) };
    println!(
        "| planner | scenarios | grounded | fields complete | precision (steps) | constraint compliance | response length (chars) | latency (ms) |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for (mode, r) in &rows {
        let who = if uses_model {
            format!("model `{}`, {mode}", options.model)
        } else {
            "offline planner (word matching, no model)".into()
        };
        println!(
            "| {who} | {} | {} | {} | {} ({}/{}) | {} | {:.0} | {:.1} |",
            r.scenarios,
            r.grounded,
            pct(r.fields_complete, r.scenarios),
            pct(r.correct_steps, r.steps),
            r.correct_steps,
            r.steps,
            pct(r.compliant, r.scenarios),
            r.reply_chars as f64 / r.scenarios.max(1) as f64,
            r.latency_ms / r.scenarios.max(1) as f64,
        );
    }
    eprintln!(
        "{} scenarios x {} modes in {:.0} s (each runs the whole graph)",
        SCENARIOS.len(),
        modes.len(),
        started.elapsed().as_secs_f64()
    );
}

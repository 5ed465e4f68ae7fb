//! The key geometric elements of the chapter 5 evaluation set, sample by sample, against their
//! ground truth: which shape each object's contact took, its face count, and the tangent, centre,
//! face-normal and axis errors (degrees, mm) that the stage scores are made of.
//!
//!   cargo run --release -p cellflow-manipulation --example ch5_elements -- TASK full|partial N
//!
//! TASK is the index into `Task::ALL` (0 screwdriver, 1 spanner + bolt, 2 spanner + nail,
//! 3 hammer + nail); the first N samples of the default set are listed.

use cellflow_manipulation::evaluation::{SceneOptions, Task, Tolerance, ViewKind, evaluate, generate};
use cellflow_manipulation::geometry::GeometryOptions;
use cellflow_manipulation::geometry::labelled_cloud::{LabelledCloudOptions, LabelledPoints, tool_and_part_elements};
use nalgebra::Vector3;
fn ang(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.normalize().dot(&b.normalize()).clamp(-1.0, 1.0).acos().to_degrees()
}
fn line(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let d = ang(a, b);
    d.min(180.0 - d)
}
fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() != 4 {
        usage();
    }
    let task = match a[1].parse::<usize>().ok().and_then(|k| Task::ALL.get(k)) {
        Some(task) => *task,
        None => usage(),
    };
    let view = match a[2].as_str() {
        "full" => ViewKind::Full,
        "partial" => ViewKind::Partial,
        _ => usage(),
    };
    let n: usize = a[3].parse().unwrap_or_else(|_| usage());
    let o = SceneOptions::default();
    for i in 0..n {
        let s = generate(task, view, i, &o);
        let ok = evaluate(&s).passed(&Tolerance::default());
        let points = LabelledPoints { xyz: &s.xyz, normal: Some(&s.normal), label: Some(&s.label) };
        let options = LabelledCloudOptions { geometry: GeometryOptions::new(task.function()), normal_k: 10 };
        let (t, p) = match tool_and_part_elements(&points, &options) {
            Ok(e) => e,
            Err(e) => {
                println!("#{i} error {e}");
                continue;
            }
        };
        let pa = ang(&p.axis, &s.part.axis);
        let pc = (p.contact_centre - s.part.contact).norm() * 1000.0;
        let pt = p.tangent.map(|pt| s.part.tangents.iter().map(|g| line(&pt, g)).fold(f64::INFINITY, f64::min));
        let (tt, tc) = match s.tool.screw {
            Some(sc) => (t.tangent.map(|x| line(&x, &sc.tangent)), {
                let pt =
                    if task == Task::ScrewdriverScrew { t.tip.unwrap_or(t.contact_centre) } else { t.contact_centre };
                (pt - sc.point).norm() * 1000.0
            }),
            None => (
                None,
                s.tool
                    .strike_faces
                    .iter()
                    .map(|(c, _)| (t.contact_centre - c).norm() * 1000.0)
                    .fold(f64::INFINITY, f64::min),
            ),
        };
        let tn = t
            .faces
            .first()
            .map(|f| s.tool.strike_faces.iter().map(|(_, n)| ang(&f.normal, n)).fold(f64::INFINITY, f64::min));
        println!(
            "#{i:2} {:?} σ{:.1} | tool {:?}/{} tan {:>5} centre {:5.1}mm n {:>5} | part {:?}/{} axis {:5.1}° [{}] centre {:5.1}mm tan {:>5}",
            ok.map(|b| if b { 1 } else { 0 }),
            s.depth_sigma * 1000.0,
            t.shape,
            t.faces.len(),
            tt.map(|x| format!("{x:.1}")).unwrap_or("-".into()),
            tc,
            tn.map(|x| format!("{x:.1}")).unwrap_or("-".into()),
            p.shape,
            p.faces.len(),
            pa,
            p.confidence.axis.source,
            pc,
            pt.map(|x| format!("{x:.1}")).unwrap_or("-".into())
        );
    }
}

fn usage() -> ! {
    eprintln!("usage: ch5_elements TASK(0..3) full|partial N");
    std::process::exit(2);
}

//! Generates the bundled sample of `graphs/ch5_trajectory_demo.yaml`: an affordance-labelled
//! point cloud (binary PLY, `label` = 100·object + affordance, see `cellflow_schemas::affordance`) of a
//! hammer held by a UR5 at the simulator's home pose and of a nail standing on a table, sampled
//! from analytic shapes with exact outward normals. Prints the TCP pose and the tool capsules the
//! graph needs.
//!
//!   cargo run -p cellflow-robot --example ch5_sample_data -- graphs/data/ch5/hammer_and_nail.ply
//!
//! World frame = robot base frame, z up. Sizes in metres.

use std::f64::consts::TAU;

use cellflow_robot::kinematics::UR5;
use cellflow_robot::ur_sim::HOME_JOINTS;
use cellflow_schemas::affordance::{AffordanceLabel, ObjectRole, encode_label};
use cellflow_schemas::{PointCloud, PointCloudView};
use nalgebra::{Point3, Vector3};

/// Where the handle axis runs below the TCP, and the hammer's dimensions.
const HANDLE_DROP: f64 = 0.03;
const HANDLE_RADIUS: f64 = 0.012;
const HANDLE_BACK: f64 = 0.06;
const HANDLE_FRONT: f64 = 0.12;
const HEAD_LENGTH: f64 = 0.03;
const HEAD_HALF_WIDTH: f64 = 0.015;
const HEAD_TOP: f64 = 0.02;
const HEAD_BOTTOM: f64 = 0.06;
/// The nail: on a table top at this height, at this (x, y).
const TABLE_TOP: f64 = 0.10;
const NAIL_XY: [f64; 2] = [-0.40, -0.30];
const NAIL_LENGTH: f64 = 0.04;
const NAIL_RADIUS: f64 = 0.003;
const NAIL_HEAD_RADIUS: f64 = 0.008;
/// Sampling step.
const STEP: f64 = 0.004;

struct Cloud {
    xyz: Vec<[f32; 3]>,
    normal: Vec<[f32; 3]>,
    label: Vec<u16>,
}

impl Cloud {
    fn add(&mut self, p: Point3<f64>, n: Vector3<f64>, role: ObjectRole, affordance: AffordanceLabel) {
        self.xyz.push([p.x as f32, p.y as f32, p.z as f32]);
        self.normal.push([n.x as f32, n.y as f32, n.z as f32]);
        self.label.push(encode_label(role, affordance));
    }

    /// A rectangle `origin + s·u + t·v` (s ∈ [0, |u|], t ∈ [0, |v|]) with normal `n`.
    fn rectangle(
        &mut self,
        origin: Point3<f64>,
        u: Vector3<f64>,
        v: Vector3<f64>,
        role: ObjectRole,
        a: AffordanceLabel,
    ) {
        let n = u.cross(&v).normalize();
        let (nu, nv) = ((u.norm() / STEP).ceil() as usize, (v.norm() / STEP).ceil() as usize);
        for i in 0..=nu {
            for j in 0..=nv {
                self.add(origin + u * (i as f64 / nu as f64) + v * (j as f64 / nv as f64), n, role, a);
            }
        }
    }

    /// The side of a cylinder along `axis` (unit) from `base`, `length` long.
    fn cylinder(
        &mut self,
        base: Point3<f64>,
        axis: Vector3<f64>,
        length: f64,
        radius: f64,
        role: ObjectRole,
        a: AffordanceLabel,
    ) {
        let e1 = axis.cross(&if axis.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() }).normalize();
        let e2 = axis.cross(&e1);
        let around = ((TAU * radius / STEP).ceil() as usize).max(8);
        let along = (length / STEP).ceil() as usize;
        for i in 0..=along {
            for k in 0..around {
                let phi = TAU * k as f64 / around as f64;
                let n = e1 * phi.cos() + e2 * phi.sin();
                self.add(base + axis * (length * i as f64 / along as f64) + n * radius, n, role, a);
            }
        }
    }

    /// A disc of `radius` about `centre` with normal `n` (z up or down only).
    fn disc(&mut self, centre: Point3<f64>, radius: f64, n: Vector3<f64>, role: ObjectRole, a: AffordanceLabel) {
        let steps = (radius / STEP * 2.0).ceil() as i64;
        for i in -steps..=steps {
            for j in -steps..=steps {
                let (x, y) = (i as f64 * STEP / 2.0, j as f64 * STEP / 2.0);
                if x * x + y * y <= radius * radius {
                    self.add(centre + Vector3::new(x, y, 0.0), n, role, a);
                }
            }
        }
    }
}

fn main() {
    let Some(out) = std::env::args().nth(1) else {
        eprintln!("usage: ch5_sample_data OUT.ply");
        std::process::exit(2);
    };
    let tcp = UR5.forward(&HOME_JOINTS);
    let p = Point3::from(tcp.translation.vector);
    let mut cloud = Cloud { xyz: vec![], normal: vec![], label: vec![] };
    use AffordanceLabel::{Grasp, Hammer, None as Plain};
    use ObjectRole::{Part, Tool};

    // The hammer: handle along +x below the TCP (grasp), head at the front end; its bottom face
    // (normal −z) is the striking face.
    let axis_start = p + Vector3::new(-HANDLE_BACK, 0.0, -HANDLE_DROP);
    cloud.cylinder(axis_start, Vector3::x(), HANDLE_BACK + HANDLE_FRONT, HANDLE_RADIUS, Tool, Grasp);
    let h0 = p + Vector3::new(HANDLE_FRONT, -HEAD_HALF_WIDTH, -HANDLE_DROP - HEAD_BOTTOM);
    let (dx, dy, dz) = (
        Vector3::new(HEAD_LENGTH, 0.0, 0.0),
        Vector3::new(0.0, 2.0 * HEAD_HALF_WIDTH, 0.0),
        Vector3::new(0.0, 0.0, HEAD_TOP + HEAD_BOTTOM),
    );
    cloud.rectangle(h0, dy, dx, Tool, Hammer); // bottom: dy × dx = −z
    cloud.rectangle(h0 + dz, dx, dy, Tool, Plain); // top
    cloud.rectangle(h0, dx, dz, Tool, Plain); // −y side
    cloud.rectangle(h0 + dy, dz, dx, Tool, Plain); // +y side
    cloud.rectangle(h0 + dx, dy, dz, Tool, Plain); // front (+x)

    // The nail: a shaft standing on the table, a head on top whose upper face is struck.
    let foot = Point3::new(NAIL_XY[0], NAIL_XY[1], TABLE_TOP);
    cloud.cylinder(foot, Vector3::z(), NAIL_LENGTH, NAIL_RADIUS, Part, Plain);
    let head = foot + Vector3::new(0.0, 0.0, NAIL_LENGTH);
    cloud.disc(head, NAIL_HEAD_RADIUS, Vector3::z(), Part, Hammer);
    cloud.disc(head - Vector3::new(0.0, 0.0, 0.002), NAIL_HEAD_RADIUS, -Vector3::z(), Part, Plain);

    let msg = PointCloud::from_slices("world", 0, &cloud.xyz, None, Some(&cloud.normal), Some(&cloud.label))
        .expect("one normal and label per point");
    let view = PointCloudView::parse(&msg).expect("a cloud just built");
    let file = std::fs::File::create(&out).unwrap_or_else(|e| {
        eprintln!("{out}: {e}");
        std::process::exit(1);
    });
    if let Err(e) = cellflow_formats::ply::write_cloud(std::io::BufWriter::new(file), "cellflow ch5 sample data", &view)
    {
        eprintln!("{out}: {e}");
        std::process::exit(1);
    }
    let q = tcp.rotation.coords;
    println!("wrote {} points to {out}", cloud.xyz.len());
    println!("tcp_observed: [{}, {}, {}, {}, {}, {}, {}]", p.x, p.y, p.z, q.x, q.y, q.z, q.w);
    // The tool as capsules in the TCP frame (handle, head), rows of robot/safety's tool_capsules.
    let local = |w: Vector3<f64>| tcp.rotation.inverse() * w;
    let (a, b) =
        (local(Vector3::new(-HANDLE_BACK, 0.0, -HANDLE_DROP)), local(Vector3::new(HANDLE_FRONT, 0.0, -HANDLE_DROP)));
    let head_x = HANDLE_FRONT + HEAD_LENGTH / 2.0;
    let r = HEAD_HALF_WIDTH;
    let (c, d) = (
        local(Vector3::new(head_x, 0.0, -HANDLE_DROP + HEAD_TOP - r)),
        local(Vector3::new(head_x, 0.0, -HANDLE_DROP - HEAD_BOTTOM + r)),
    );
    let f = |v: Vector3<f64>| format!("{:.4}, {:.4}, {:.4}", v.x + 0.0, v.y + 0.0, v.z + 0.0);
    println!("tool_capsules: [[{}, {}, {HANDLE_RADIUS}], [{}, {}, {r}]]", f(a), f(b), f(c), f(d));
}

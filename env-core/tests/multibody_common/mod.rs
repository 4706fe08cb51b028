//! A vehicle-shaped model for the closed-loop, allocation and timing tests: 13 bodies (2
//! massless chain links), 22 coordinates, 6 constraint equations (per front corner: two rods
//! for the upper arm and one tie rod to the steering rack, on a knuckle with a spherical joint
//! on the lower arm), 16 independent coordinates. Geometry is plausible, not the project's
//! vehicle file.
#![allow(dead_code)]

use ridegym_core::multibody::{BodyDef, BodyId, GROUND, Joint, Mat3, Model, ModelBuilder, Vec3};

pub const G: f64 = 9.81;

pub struct Vehicle {
    pub model: Model,
    pub chassis: BodyId,
    pub wheels: [BodyId; 4],
    pub wheel_radius: f64,
}

fn diag(a: f64, b: f64, c: f64) -> Mat3 {
    Mat3::from_diagonal(&Vec3::new(a, b, c))
}

pub fn vehicle() -> Vehicle {
    let mut b = ModelBuilder::new(Vec3::new(0.0, 0.0, -G));
    let chassis = b
        .add_body(BodyDef {
            placement: Vec3::new(0.0, 0.0, 0.75),
            mass: 2000.0,
            inertia: diag(700.0, 3200.0, 3400.0),
            ..BodyDef::new("chassis", GROUND, Joint::Floating)
        })
        .unwrap();
    let xf = 1.767;
    let xr = -2.333;
    let mut wheels = Vec::new();
    let rack = b
        .add_body(BodyDef {
            placement: Vec3::new(xf - 0.15, 0.0, -0.35),
            mass: 3.0,
            inertia: diag(0.1, 0.01, 0.1),
            ..BodyDef::new("rack", Some(chassis), Joint::Prismatic { axis: Vec3::y() })
        })
        .unwrap();
    b.add_joint_spring_damper(rack, 0, 2e6, 2e3, 0.0, 0.0)
        .unwrap();
    b.prefer_independent(rack, 0).unwrap();
    for side in [1.0, -1.0] {
        let la = b
            .add_body(BodyDef {
                placement: Vec3::new(xf, 0.35 * side, -0.45),
                mass: 10.0,
                com: Vec3::new(0.0, 0.18 * side, 0.0),
                inertia: diag(0.15, 0.05, 0.18),
                ..BodyDef::new(
                    "lower_arm",
                    Some(chassis),
                    Joint::Revolute { axis: Vec3::x() },
                )
            })
            .unwrap();
        b.add_joint_spring_damper(la, 0, 4.5e4, 0.0, 0.0, -4.0e3 * side)
            .unwrap();
        b.prefer_independent(la, 0).unwrap();
        let kn = b
            .add_body(BodyDef {
                placement: Vec3::new(0.0, 0.35 * side, 0.0),
                mass: 25.0,
                com: Vec3::new(0.0, 0.02 * side, 0.15),
                inertia: diag(0.6, 0.5, 0.3),
                ..BodyDef::new("knuckle", Some(la), Joint::Spherical)
            })
            .unwrap();
        let wheel = b
            .add_body(BodyDef {
                placement: Vec3::new(0.0, 0.10 * side, 0.12),
                mass: 20.0,
                inertia: diag(1.0, 1.8, 1.0),
                ..BodyDef::new("front_wheel", Some(kn), Joint::Revolute { axis: Vec3::y() })
            })
            .unwrap();
        wheels.push(wheel);
        let ubj = Vec3::new(0.0, -0.03 * side, 0.30);
        for dx in [0.15, -0.15] {
            b.add_distance_constraint(
                Some(chassis),
                Vec3::new(xf + dx, 0.40 * side, -0.15),
                Some(kn),
                ubj,
                None,
            )
            .unwrap();
        }
        b.add_distance_constraint(
            Some(rack),
            Vec3::new(0.0, 0.35 * side, 0.0),
            Some(kn),
            Vec3::new(-0.15, -0.02 * side, 0.1),
            None,
        )
        .unwrap();
        // damper chassis -> lower arm
        b.add_point_spring_damper(
            Some(chassis),
            Vec3::new(xf, 0.50 * side, 0.0),
            Some(la),
            Vec3::new(0.0, 0.25 * side, 0.0),
            0.0,
            3.0e3,
            0.4,
            0.0,
        )
        .unwrap();
    }
    let lz = b
        .add_body(BodyDef {
            placement: Vec3::new(xr, 0.0, -0.40),
            ..BodyDef::new(
                "rear_heave_link",
                Some(chassis),
                Joint::Prismatic { axis: Vec3::z() },
            )
        })
        .unwrap();
    let lr = b
        .add_body(BodyDef::new(
            "rear_roll_link",
            Some(lz),
            Joint::Revolute { axis: Vec3::x() },
        ))
        .unwrap();
    let axle = b
        .add_body(BodyDef {
            mass: 148.5,
            inertia: diag(60.0, 5.0, 60.0),
            ..BodyDef::new("rear_axle", Some(lr), Joint::Revolute { axis: Vec3::y() })
        })
        .unwrap();
    b.add_joint_spring_damper(lz, 0, 1.2e5, 0.0, 0.0, -1.1e4)
        .unwrap();
    b.add_joint_spring_damper(lr, 0, 5.0e4, 0.0, 0.0, 0.0)
        .unwrap();
    b.add_joint_spring_damper(axle, 0, 4.0e5, 0.0, 0.0, 0.0)
        .unwrap();
    for side in [1.0, -1.0] {
        let w = b
            .add_body(BodyDef {
                placement: Vec3::new(0.0, 0.8 * side, 0.0),
                mass: 20.0,
                inertia: diag(1.0, 1.8, 1.0),
                ..BodyDef::new(
                    "rear_wheel",
                    Some(axle),
                    Joint::Revolute { axis: Vec3::y() },
                )
            })
            .unwrap();
        wheels.push(w);
        b.add_point_spring_damper(
            Some(chassis),
            Vec3::new(xr, 0.6 * side, 0.1),
            Some(axle),
            Vec3::new(0.0, 0.6 * side, 0.0),
            0.0,
            4.0e3,
            0.5,
            0.0,
        )
        .unwrap();
    }
    let n = b.n_coords();
    let model = b.build(&vec![0.0; n]).unwrap();
    Vehicle {
        model,
        chassis,
        wheels: [wheels[0], wheels[1], wheels[2], wheels[3]],
        wheel_radius: 0.3495,
    }
}

/// Road height under x: flat with one 60 mm, 400 mm circular bump at x = 5 m.
pub fn road(x: f64) -> f64 {
    let (h, w) = (0.06, 0.4);
    let r = (h * h + w * w / 4.0) / (2.0 * h);
    let dx = x - 5.0;
    if dx.abs() < w / 2.0 {
        (r * r - dx * dx).sqrt() - (r - h)
    } else {
        0.0
    }
}

/// Point-contact vertical tyre forces (test only): stiff radial spring-damper under each wheel.
pub fn apply_tyres(v: &mut Vehicle) {
    for &w in &v.wheels {
        let c = v.model.body_position(w);
        let vel = v.model.point_velocity(w, Vec3::zeros());
        let pen = road(c.x) + v.wheel_radius - c.z;
        if pen > 0.0 {
            let f = (2.5e5 * pen - 1.0e3 * vel.z).max(0.0);
            let p = Vec3::new(c.x, c.y, c.z - v.wheel_radius);
            v.model.apply_force(w, p, Vec3::new(0.0, 0.0, f));
        }
    }
}

/// Preallocated RK4 on the independent coordinates with tyre forces at every stage; `check`
/// sees the model after each update (with the tyre forces applied).
pub struct Rk4 {
    k: [Vec<f64>; 8],
    qs: Vec<f64>,
    vs: Vec<f64>,
    acc: Vec<f64>,
}

impl Rk4 {
    pub fn new(n: usize) -> Self {
        Rk4 {
            k: std::array::from_fn(|_| vec![0.0; n]),
            qs: vec![0.0; n],
            vs: vec![0.0; n],
            acc: vec![0.0; n],
        }
    }

    pub fn step(
        &mut self,
        v: &mut Vehicle,
        q: &mut [f64],
        qd: &mut [f64],
        h: f64,
        check: &mut dyn FnMut(&Model),
    ) {
        let n = q.len();
        for s in 0..4 {
            let c = [0.0, 0.5, 0.5, 1.0][s] * h;
            for i in 0..n {
                let (dq, dv) = if s == 0 {
                    (0.0, 0.0)
                } else {
                    (self.k[2 * (s - 1)][i], self.k[2 * s - 1][i])
                };
                self.qs[i] = q[i] + c * dq;
                self.vs[i] = qd[i] + c * dv;
            }
            v.model.update(&self.qs, &self.vs).expect("update");
            apply_tyres(v);
            check(&v.model);
            v.model.accelerations(&mut self.acc).expect("accelerations");
            self.k[2 * s].copy_from_slice(&self.vs);
            self.k[2 * s + 1].copy_from_slice(&self.acc);
        }
        for i in 0..n {
            let k = &self.k;
            q[i] += h / 6.0 * (k[0][i] + 2.0 * k[2][i] + 2.0 * k[4][i] + k[6][i]);
            qd[i] += h / 6.0 * (k[1][i] + 2.0 * k[3][i] + 2.0 * k[5][i] + k[7][i]);
        }
    }
}

/// Independent state of the vehicle driving at `speed` (m/s) along x, wheels rolling.
pub fn initial_state(v: &Vehicle, speed: f64) -> (Vec<f64>, Vec<f64>) {
    let m = &v.model;
    let q: Vec<f64> = m
        .independent()
        .iter()
        .map(|&k| m.coordinates()[k])
        .collect();
    let mut qd = vec![0.0; q.len()];
    let pos = |k: usize| {
        m.independent()
            .iter()
            .position(|&j| j == k)
            .expect("independent")
    };
    qd[pos(m.coord_index(v.chassis, 0))] = speed;
    for &w in &v.wheels {
        qd[pos(m.coord_index(w, 0))] = speed / v.wheel_radius;
    }
    (q, qd)
}

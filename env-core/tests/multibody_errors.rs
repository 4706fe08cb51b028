//! Bad models and bad inputs return CoreError, never panic.

use ridegym_core::CoreError;
use ridegym_core::multibody::{BodyDef, BodyId, GROUND, Joint, Mat3, ModelBuilder, Vec3};

fn pendulum_def(name: &str, parent: Option<BodyId>) -> BodyDef {
    BodyDef {
        mass: 1.0,
        com: Vec3::new(0.0, 0.0, -1.0),
        inertia: Mat3::identity() * 0.01,
        ..BodyDef::new(name, parent, Joint::Revolute { axis: Vec3::y() })
    }
}

/// A parent that is not yet added (child before parent, or unknown id) is a Model error.
#[test]
fn parent_after_child_is_rejected() {
    let mut b = ModelBuilder::new(Vec3::zeros());
    let e = b
        .add_body(pendulum_def("child", Some(BodyId(1))))
        .unwrap_err();
    assert!(matches!(e, CoreError::Model(_)), "{e:?}");
    b.add_body(pendulum_def("a", GROUND)).unwrap();
    assert!(b.add_body(pendulum_def("self", Some(BodyId(1)))).is_err());
}

/// Negative or non-finite mass, non-finite / asymmetric / indefinite inertia, zero axis,
/// non-finite placement are InvalidValue errors naming the field.
#[test]
fn bad_body_values_are_rejected() {
    let mut b = ModelBuilder::new(Vec3::zeros());
    let cases = [
        BodyDef {
            mass: -1.0,
            ..pendulum_def("neg", GROUND)
        },
        BodyDef {
            mass: f64::NAN,
            ..pendulum_def("nan", GROUND)
        },
        BodyDef {
            inertia: Mat3::identity() * f64::INFINITY,
            ..pendulum_def("inf", GROUND)
        },
        BodyDef {
            inertia: Mat3::new(1.0, 0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
            ..pendulum_def("asym", GROUND)
        },
        BodyDef {
            inertia: Mat3::from_diagonal(&Vec3::new(1.0, -0.5, 1.0)),
            ..pendulum_def("indef", GROUND)
        },
        BodyDef {
            joint: Joint::Revolute {
                axis: Vec3::zeros(),
            },
            ..pendulum_def("axis", GROUND)
        },
        BodyDef {
            joint: Joint::Prismatic {
                axis: Vec3::new(f64::NAN, 0.0, 0.0),
            },
            ..pendulum_def("axis2", GROUND)
        },
        BodyDef {
            placement: Vec3::new(0.0, f64::NAN, 0.0),
            ..pendulum_def("pl", GROUND)
        },
        BodyDef {
            com: Vec3::new(0.0, f64::INFINITY, 0.0),
            ..pendulum_def("com", GROUND)
        },
    ];
    for d in cases {
        let name = d.name.clone();
        match b.add_body(d) {
            Err(CoreError::InvalidValue { field, .. }) => assert!(field.contains(&name), "{field}"),
            other => panic!("{name}: {other:?}"),
        }
    }
}

/// Constraints and force elements on unknown bodies or coordinates, a body joined to itself,
/// non-positive lengths and negative stiffness are errors.
#[test]
fn bad_elements_and_constraints_are_rejected() {
    let mut b = ModelBuilder::new(Vec3::zeros());
    let a = b.add_body(pendulum_def("a", GROUND)).unwrap();
    let p = Vec3::zeros();
    assert!(
        b.add_distance_constraint(Some(a), p, Some(BodyId(5)), p, None)
            .is_err()
    );
    assert!(
        b.add_point_constraint(Some(BodyId(9)), p, GROUND, p)
            .is_err()
    );
    assert!(b.add_point_constraint(Some(a), p, Some(a), p).is_err());
    assert!(b.add_point_constraint(GROUND, p, GROUND, p).is_err());
    assert!(
        b.add_distance_constraint(Some(a), p, GROUND, p, Some(-1.0))
            .is_err()
    );
    assert!(
        b.add_distance_constraint(Some(a), Vec3::new(f64::NAN, 0.0, 0.0), GROUND, p, None)
            .is_err()
    );
    assert!(b.add_joint_spring_damper(a, 1, 1.0, 0.0, 0.0, 0.0).is_err());
    assert!(
        b.add_joint_spring_damper(BodyId(3), 0, 1.0, 0.0, 0.0, 0.0)
            .is_err()
    );
    assert!(
        b.add_joint_spring_damper(a, 0, -1.0, 0.0, 0.0, 0.0)
            .is_err()
    );
    assert!(
        b.add_point_spring_damper(Some(a), p, Some(BodyId(2)), p, 1.0, 0.0, 0.1, 0.0)
            .is_err()
    );
    assert!(
        b.add_point_spring_damper(Some(a), p, GROUND, p, 1.0, f64::NAN, 0.1, 0.0)
            .is_err()
    );
    assert!(b.prefer_independent(a, 3).is_err());
}

/// Build and update reject wrong lengths and non-finite values; an unsatisfiable constraint
/// gives ConstraintsNotConverged; a rod measured at zero length is a Model error; a massless
/// leaf gives Singular from accelerations.
#[test]
fn bad_builds_and_states_are_rejected() {
    let mut b = ModelBuilder::new(Vec3::new(0.0, 0.0, -9.81));
    b.add_body(pendulum_def("a", GROUND)).unwrap();
    assert!(b.clone().build(&[0.0, 1.0]).is_err());
    assert!(b.clone().build(&[f64::NAN]).is_err());
    let mut m = b.clone().build(&[0.1]).unwrap();
    assert!(m.update(&[0.0, 0.0], &[0.0]).is_err());
    assert!(m.update(&[f64::INFINITY], &[0.0]).is_err());
    let mut acc = [0.0; 2];
    assert!(m.accelerations(&mut acc).is_err());

    // the bob tip at distance 1 from its pivot cannot reach a ground point 3 m away
    let mut far = b.clone();
    far.add_distance_constraint(
        Some(BodyId(0)),
        Vec3::new(0.0, 0.0, -1.0),
        GROUND,
        Vec3::new(3.0, 0.0, 0.0),
        Some(1.0),
    )
    .unwrap();
    let e = far.build(&[0.0]).unwrap_err();
    assert!(
        matches!(
            e,
            CoreError::ConstraintsNotConverged { .. } | CoreError::Singular(_)
        ),
        "{e:?}"
    );

    let mut zero = b.clone();
    zero.add_distance_constraint(Some(BodyId(0)), Vec3::zeros(), GROUND, Vec3::zeros(), None)
        .unwrap();
    assert!(matches!(
        zero.build(&[0.0]).unwrap_err(),
        CoreError::Model(_)
    ));

    let mut massless = ModelBuilder::new(Vec3::zeros());
    massless
        .add_body(BodyDef::new(
            "ghost",
            GROUND,
            Joint::Revolute { axis: Vec3::z() },
        ))
        .unwrap();
    let mut m = massless.build(&[0.0]).unwrap();
    let mut acc = [0.0];
    assert!(matches!(
        m.accelerations(&mut acc),
        Err(CoreError::Singular(_))
    ));

    let bad_gravity = ModelBuilder::new(Vec3::new(f64::NAN, 0.0, 0.0));
    assert!(bad_gravity.build(&[]).is_err());
}

/// A failed update leaves the model at its previous consistent state, usable afterwards.
#[test]
fn failed_update_restores_previous_state() {
    let mut b = ModelBuilder::new(Vec3::new(0.0, 0.0, -9.81));
    let crank = b
        .add_body(BodyDef {
            com: Vec3::new(0.1, 0.0, 0.0),
            ..pendulum_def("crank", GROUND)
        })
        .unwrap();
    let rocker = b
        .add_body(BodyDef {
            placement: Vec3::new(0.6, 0.0, 0.0),
            com: Vec3::new(0.25, 0.0, 0.0),
            ..pendulum_def("rocker", GROUND)
        })
        .unwrap();
    // rod of 0.2 m between crank tip (0.2) and rocker tip (0.5): reachable tip distances are
    // [0.1, 0.9] m at crank angle 0 but [0.3, 1.3] m near pi, so -3 rad is unreachable
    b.add_distance_constraint(
        Some(crank),
        Vec3::new(0.2, 0.0, 0.0),
        Some(rocker),
        Vec3::new(0.5, 0.0, 0.0),
        Some(0.2),
    )
    .unwrap();
    b.prefer_independent(crank, 0).unwrap();
    let mut m = b.build(&[0.0, 2.7]).unwrap();
    let z_before = m.coordinates().to_vec();
    assert!(m.update(&[-3.0], &[0.0]).is_err());
    assert_eq!(m.coordinates(), &z_before[..]);
    m.update(&[0.1], &[0.0]).unwrap();
    assert!(m.constraint_residual() < 1e-10);
}

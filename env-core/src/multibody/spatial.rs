//! Spatial (6-vector) algebra: `[translational; rotational]` vectors and the compact
//! spatial inertia about the global origin.

use super::{Mat3, Vec3, Vec6};
use nalgebra::Matrix6;

/// The spatial inertia `[m I, -h~; h~, J]` about the global origin (h = m g the first moment,
/// J the inertia about the origin): the structure of every M-bar and of their sums, stored in
/// 13 numbers instead of 36.
#[derive(Clone, Copy, Debug)]
pub(super) struct Inertia6 {
    pub(super) m: f64,
    pub(super) h: Vec3,
    pub(super) j: Mat3,
}

impl Inertia6 {
    pub(super) fn zero() -> Self {
        Inertia6 {
            m: 0.0,
            h: Vec3::zeros(),
            j: Mat3::zeros(),
        }
    }
    pub(super) fn mul(&self, v: &Vec6) -> Vec6 {
        let s = top(v);
        let w = bot(v);
        six(s * self.m - self.h.cross(&w), self.h.cross(&s) + self.j * w)
    }
    pub(super) fn add(&mut self, o: &Inertia6) {
        self.m += o.m;
        self.h += o.h;
        self.j += o.j;
    }
    pub(super) fn to_matrix(self) -> Matrix6<f64> {
        let mut out = Matrix6::zeros();
        let hx = self.h.cross_matrix();
        out.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(Mat3::identity() * self.m));
        out.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-hx));
        out.fixed_view_mut::<3, 3>(3, 0).copy_from(&hx);
        out.fixed_view_mut::<3, 3>(3, 3).copy_from(&self.j);
        out
    }
}

#[inline]
pub(super) fn top(v: &Vec6) -> Vec3 {
    Vec3::new(v[0], v[1], v[2])
}
#[inline]
pub(super) fn bot(v: &Vec6) -> Vec3 {
    Vec3::new(v[3], v[4], v[5])
}
#[inline]
pub(super) fn six(a: Vec3, b: Vec3) -> Vec6 {
    Vec6::new(a.x, a.y, a.z, b.x, b.y, b.z)
}

/// 6-vector dot product written out on fixed-size arrays (constant indices, no loop), as two
/// partial sums over the even and the odd entries: adjacent entries then sit in the two lanes
/// of one SSE2 register, so the compiler forms it in 3 multiplications and 2 additions of
/// pairs. The order of the additions is fixed, so the result does not depend on the machine.
#[inline(always)]
pub(super) fn dot6(a: &Vec6, b: &Vec6) -> f64 {
    let a: &[f64; 6] = a.as_ref();
    let b: &[f64; 6] = b.as_ref();
    (a[0] * b[0] + a[2] * b[2] + a[4] * b[4]) + (a[1] * b[1] + a[3] * b[3] + a[5] * b[5])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inertia6_mul_matches_matrix() {
        let i6 = Inertia6 {
            m: 2.0,
            h: Vec3::new(0.1, -0.4, 0.3),
            j: Mat3::new(1.0, 0.1, 0.0, 0.1, 2.0, 0.2, 0.0, 0.2, 3.0),
        };
        let v = Vec6::new(0.5, -1.0, 2.0, 0.3, 0.1, -0.7);
        assert!((i6.mul(&v) - i6.to_matrix() * v).norm() < 1e-14);
    }
}

//! The classical RK4 step the multibody tests integrate with (written once, for every test).

use ridegym_core::multibody::Model;

/// One classical RK4 step of the independent coordinates; `check` runs after every update.
pub fn rk4_step(
    model: &mut Model,
    q: &mut [f64],
    v: &mut [f64],
    h: f64,
    check: &mut dyn FnMut(&Model),
) {
    let n = q.len();
    let mut acc = vec![0.0; n];
    let mut kq = [vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    let mut kv = [vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    let mut qs = q.to_vec();
    let mut vs = v.to_vec();
    for s in 0..4 {
        if s > 0 {
            let c = if s == 3 { h } else { 0.5 * h };
            for i in 0..n {
                qs[i] = q[i] + c * kq[s - 1][i];
                vs[i] = v[i] + c * kv[s - 1][i];
            }
        }
        model.update(&qs, &vs).expect("update");
        check(model);
        model.accelerations(&mut acc).expect("accelerations");
        kq[s].copy_from_slice(&vs);
        kv[s].copy_from_slice(&acc);
    }
    for i in 0..n {
        q[i] += h / 6.0 * (kq[0][i] + 2.0 * kq[1][i] + 2.0 * kq[2][i] + kq[3][i]);
        v[i] += h / 6.0 * (kv[0][i] + 2.0 * kv[1][i] + 2.0 * kv[2][i] + kv[3][i]);
    }
}

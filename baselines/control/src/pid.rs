//! PID speed controller with anti-windup, a filtered derivative on the measurement, output
//! limits, and SIMC tuning for the vehicle's speed loop.
//!
//! # Control law (discrete, sample time `dt`)
//!
//! ```text
//! e_k = r_k - y_k
//! P_k = kp e_k                                        proportional on the error
//! D_k = tf/(tf+dt) D_{k-1} - kd/(tf+dt) (y_k - y_{k-1})  derivative on the measurement,
//!                                                     first-order filter, backward Euler
//! v_k = P_k + I_k + D_k,   u_k = clamp(v_k, u_min, u_max)
//! I_{k+1} = clamp(I_k + ki e_k dt + (dt / T_t)(u_k - v_k), I_min, I_max)
//! ```
//!
//! The derivative acts on the measurement so that a set-point step gives no derivative kick;
//! the backward-Euler filter is stable for every `tf >= 0` and `dt > 0` (`tf = 0` is a plain
//! backward difference). Anti-windup is twofold: back-calculation with tracking time `T_t`
//! (Astrom and Hagglund: the integrator is driven towards the value that just saturates the
//! output; default `T_t = sqrt(T_i T_d)`, or `T_i` without derivative, with the factor
//! `dt / T_t` capped at 1), and a clamp of the integral term to `[I_min, I_max]`. On the first
//! call (or after [`Pid::reset`]) there is no previous measurement and `D = 0`.
//!
//! # Tuning (SIMC, Skogestad 2003)
//!
//! Speed-loop plant: `v' = k a`, the actual acceleration `a` following the command through a
//! first-order actuator lag, `tau a' = a_cmd - a`, and a zero-order hold of `dt`, i.e.
//! `G(s) = k e^{-theta s} / (s (tau s + 1))` with the hold's effective delay `theta = dt / 2`.
//! For this integrating process with lag the SIMC PID rule (series form) is
//! `K_c = 1 / (k (tau_c + theta))`, `tau_I = 4 (tau_c + theta)`, `tau_D = tau`, with the
//! closed-loop time constant `tau_c` the one design choice (Skogestad's default for tight
//! control is `tau_c = theta`; for passenger comfort choose it from the acceleration you
//! accept: a speed error `dv` produces an initial command of about `dv / (k tau_c)`).
//! Parallel gains: `kp = K_c (1 + tau_D / tau_I)`, `ki = K_c / tau_I`, `kd = K_c tau_D`;
//! derivative filter `tf = tau_D / 10`.
//!
//! **Predicted set-point response.** Without delay and filter, with `T = 2 (tau_c + theta)`,
//! the loop with derivative on the measurement gives
//! `y/r = ((2T + tau) s + 1) / ((tau s + 1)(T s + 1)^2)` (the integrator and the lag make a
//! double closed-loop pole at `-1/T`; the proportional and integral action on the error add
//! the zero). [`simc_predicted_overshoot`] evaluates its step response in closed form. (With
//! the derivative on the error as well, the zero would be `2T s + 1` and the overshoot
//! `e^-2 = 13.5 %`, the classical SIMC figure.)

use thiserror::Error;

/// Errors of the PID controller.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum PidError {
    /// A parameter or an input is non-finite or out of its range.
    #[error("invalid value for `{name}`: {value} (allowed: {allowed})")]
    InvalidParameter {
        /// The parameter's name.
        name: &'static str,
        /// The offending value.
        value: f64,
        /// The allowed range, as text.
        allowed: &'static str,
    },
    /// The control output overflowed to a non-finite value (inputs too large).
    #[error("non-finite control output")]
    NonFiniteOutput,
}

fn check(name: &'static str, value: f64, ok: bool, allowed: &'static str) -> Result<f64, PidError> {
    if ok && !value.is_nan() {
        Ok(value)
    } else {
        Err(PidError::InvalidParameter {
            name,
            value,
            allowed,
        })
    }
}

fn finite(name: &'static str, value: f64) -> Result<f64, PidError> {
    check(name, value, value.is_finite(), "finite")
}

fn finite_non_negative(name: &'static str, value: f64) -> Result<f64, PidError> {
    check(
        name,
        value,
        value.is_finite() && value >= 0.0,
        "finite, >= 0",
    )
}

fn finite_positive(name: &'static str, value: f64) -> Result<f64, PidError> {
    check(name, value, value.is_finite() && value > 0.0, "finite, > 0")
}

/// A PID controller (parallel form) with its state. Units: output per unit of error, e.g.
/// m/s^2 per m/s for the speed loop.
#[derive(Debug, Clone, PartialEq)]
pub struct Pid {
    /// Proportional gain (output / error), >= 0.
    pub kp: f64,
    /// Integral gain (output / (error s)), >= 0.
    pub ki: f64,
    /// Derivative gain (output s / error), >= 0.
    pub kd: f64,
    /// Time constant of the derivative's first-order filter (s), >= 0.
    pub tf: f64,
    /// Lower limit of the integral term (output units; may be -inf).
    pub integral_min: f64,
    /// Upper limit of the integral term (output units; may be +inf).
    pub integral_max: f64,
    /// Lower limit of the output (may be -inf).
    pub output_min: f64,
    /// Upper limit of the output (may be +inf).
    pub output_max: f64,
    /// Back-calculation tracking time constant `T_t` (s, > 0); `None` disables it.
    pub tracking_time: Option<f64>,
    integral: f64,
    derivative: f64,
    previous_measurement: Option<f64>,
}

impl Pid {
    /// A PID with gains `kp`, `ki`, `kd` (>= 0) and derivative filter time constant `tf` (s,
    /// >= 0), no limits, and back-calculation with the default tracking time (module docs).
    pub fn new(kp: f64, ki: f64, kd: f64, tf: f64) -> Result<Self, PidError> {
        finite_non_negative("kp", kp)?;
        finite_non_negative("ki", ki)?;
        finite_non_negative("kd", kd)?;
        finite_non_negative("tf", tf)?;
        let tracking_time = if ki > 0.0 && kp > 0.0 {
            let ti = kp / ki;
            let td = kd / kp;
            Some(if td > 0.0 { (ti * td).sqrt() } else { ti })
        } else {
            None
        };
        Ok(Self {
            kp,
            ki,
            kd,
            tf,
            integral_min: f64::NEG_INFINITY,
            integral_max: f64::INFINITY,
            output_min: f64::NEG_INFINITY,
            output_max: f64::INFINITY,
            tracking_time,
            integral: 0.0,
            derivative: 0.0,
            previous_measurement: None,
        })
    }

    /// SIMC tuning (module docs) for the plant `k / (s (tau s + 1))` sampled every
    /// `sample_time` (s): `plant_gain` `k` (e.g. 1 for speed per acceleration), actuator lag
    /// `actuator_tau` (s, >= 0), desired closed-loop time constant `closed_loop_tau` (s, > 0).
    pub fn tune_simc(
        plant_gain: f64,
        actuator_tau: f64,
        closed_loop_tau: f64,
        sample_time: f64,
    ) -> Result<Self, PidError> {
        let k = finite_positive("plant_gain", plant_gain)?;
        let tau = finite_non_negative("actuator_tau", actuator_tau)?;
        let tau_c = finite_positive("closed_loop_tau", closed_loop_tau)?;
        let dt = finite_positive("sample_time", sample_time)?;
        let theta = dt / 2.0;
        let kc = 1.0 / (k * (tau_c + theta));
        let tau_i = 4.0 * (tau_c + theta);
        let tau_d = tau;
        Self::new(
            kc * (1.0 + tau_d / tau_i),
            kc / tau_i,
            kc * tau_d,
            tau_d / 10.0,
        )
    }

    /// Sets the output limits (`min < max`; infinities allowed, NaN not).
    pub fn with_output_limits(mut self, min: f64, max: f64) -> Result<Self, PidError> {
        check("output_min", min, min < max, "< output_max, not NaN")?;
        check("output_max", max, true, "not NaN")?;
        self.output_min = min;
        self.output_max = max;
        Ok(self)
    }

    /// Sets the limits of the integral term (`min <= 0 <= max`; infinities allowed, NaN not).
    pub fn with_integral_limits(mut self, min: f64, max: f64) -> Result<Self, PidError> {
        check("integral_min", min, min <= 0.0, "<= 0, not NaN")?;
        check("integral_max", max, max >= 0.0, ">= 0, not NaN")?;
        self.integral_min = min;
        self.integral_max = max;
        self.integral = self.integral.clamp(min, max);
        Ok(self)
    }

    /// Sets the back-calculation tracking time (s, > 0), or disables it with `None`.
    pub fn with_tracking_time(mut self, tracking_time: Option<f64>) -> Result<Self, PidError> {
        if let Some(tt) = tracking_time {
            finite_positive("tracking_time", tt)?;
        }
        self.tracking_time = tracking_time;
        Ok(self)
    }

    /// The current integral term (output units).
    pub fn integral(&self) -> f64 {
        self.integral
    }

    /// Clears the state (integral, filtered derivative, previous measurement).
    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.derivative = 0.0;
        self.previous_measurement = None;
    }

    /// One controller update: the output for the set point `reference` and the measurement
    /// `measurement` (same units), `dt` (s, > 0) after the previous update. Non-finite inputs
    /// are rejected and leave the state unchanged; the output is never NaN.
    pub fn step(&mut self, reference: f64, measurement: f64, dt: f64) -> Result<f64, PidError> {
        finite("reference", reference)?;
        finite("measurement", measurement)?;
        finite_positive("dt", dt)?;
        let error = reference - measurement;
        let proportional = self.kp * error;
        let derivative = match self.previous_measurement {
            Some(previous) => {
                let denom = self.tf + dt;
                self.tf / denom * self.derivative - self.kd / denom * (measurement - previous)
            }
            None => 0.0,
        };
        let unsaturated = proportional + self.integral + derivative;
        let output = unsaturated.clamp(self.output_min, self.output_max);
        let mut integral = self.integral + self.ki * error * dt;
        if let Some(tt) = self.tracking_time {
            integral += (dt / tt).min(1.0) * (output - unsaturated);
        }
        let integral = integral.clamp(self.integral_min, self.integral_max);
        if !(output.is_finite() && integral.is_finite() && derivative.is_finite()) {
            return Err(PidError::NonFiniteOutput);
        }
        self.integral = integral;
        self.derivative = derivative;
        self.previous_measurement = Some(measurement);
        Ok(output)
    }
}

/// The overshoot (fraction of the step) of the set-point step response that the SIMC rule
/// predicts for [`Pid::tune_simc`] with the same arguments: the response of
/// `((2T + tau) s + 1) / ((tau s + 1)(T s + 1)^2)`, `T = 2 (tau_c + dt/2)` (module docs),
/// evaluated in closed form,
/// `y(t) = 1 + A e^{-t/tau} + (B + C t) e^{-t/T}` with `A = 2 T tau / (tau - T)^2`,
/// `C = (T + tau) / (T (T - tau))`, `B = -1 - A`, maximised over `t` on a fine grid refined by
/// golden section. At `tau = T` (a removable singularity) the triple-pole form
/// `y = 1 - (1 + x - x^2) e^{-x}`, `x = t/T`, is used for `|tau - T| < 1e-4 T`, which keeps the
/// cancellation in `A` and `C` below 1e-8 and the error of the switch below ~1e-4.
pub fn simc_predicted_overshoot(
    actuator_tau: f64,
    closed_loop_tau: f64,
    sample_time: f64,
) -> Result<f64, PidError> {
    let tau = finite_non_negative("actuator_tau", actuator_tau)?;
    let tau_c = finite_positive("closed_loop_tau", closed_loop_tau)?;
    let dt = finite_positive("sample_time", sample_time)?;
    let t_cl = 2.0 * (tau_c + dt / 2.0);
    let response: Box<dyn Fn(f64) -> f64> = if tau == 0.0 {
        // y/r = (2T s + 1)/(T s + 1)^2: y = 1 - (1 - t/T) e^{-t/T}.
        Box::new(move |t: f64| 1.0 - (1.0 - t / t_cl) * (-t / t_cl).exp())
    } else if ((tau - t_cl) / t_cl).abs() < 1e-4 {
        // Triple pole: y/r = (3T s + 1)/(T s + 1)^3, y = 1 - (1 + x - x^2) e^{-x}, x = t/T.
        Box::new(move |t: f64| {
            let x = t / t_cl;
            1.0 - (1.0 + x - x * x) * (-x).exp()
        })
    } else {
        let a = 2.0 * t_cl * tau / (tau - t_cl).powi(2);
        let c = (t_cl + tau) / (t_cl * (t_cl - tau));
        let b = -1.0 - a;
        Box::new(move |t: f64| 1.0 + a * (-t / tau).exp() + (b + c * t) * (-t / t_cl).exp())
    };
    // The peak lies within a few closed-loop time constants; scan to 20 of the slowest.
    let horizon = 20.0 * t_cl.max(tau);
    let n = 20_000;
    let h = horizon / n as f64;
    let (mut best_t, mut best_y) = (0.0, response(0.0));
    for i in 1..=n {
        let t = i as f64 * h;
        let y = response(t);
        if y > best_y {
            best_t = t;
            best_y = y;
        }
    }
    let (mut lo, mut hi) = ((best_t - h).max(0.0), best_t + h);
    let g = (5f64.sqrt() - 1.0) / 2.0;
    for _ in 0..60 {
        let m1 = hi - g * (hi - lo);
        let m2 = lo + g * (hi - lo);
        if response(m1) < response(m2) {
            lo = m1;
        } else {
            hi = m2;
        }
    }
    let peak = response(0.5 * (lo + hi)).max(best_y);
    Ok((peak - 1.0).max(0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sampled speed loop: plant `v' = k a`, `tau a' = a_cmd - a`, the command held over
    /// each sample (zero-order hold), integrated exactly in `sub` sub-steps per sample so that
    /// peaks between samples are seen. Returns (peak speed, final speed, largest |command|).
    fn simulate(
        pid: &mut Pid,
        k: f64,
        tau: f64,
        dt: f64,
        reference: f64,
        duration: f64,
    ) -> (f64, f64, f64) {
        let sub = 20;
        let h = dt / sub as f64;
        let decay = (-h / tau).exp();
        let (mut v, mut a) = (0.0_f64, 0.0_f64);
        let mut peak = f64::NEG_INFINITY;
        let mut max_cmd = 0.0_f64;
        let steps = (duration / dt).round() as usize;
        for _ in 0..steps {
            let cmd = pid.step(reference, v, dt).unwrap();
            max_cmd = max_cmd.max(cmd.abs());
            for _ in 0..sub {
                // Exact solution over h with constant command: a -> cmd exponentially,
                // v integrates k a.
                let a_next = cmd + (a - cmd) * decay;
                v += k * (cmd * h + (a - cmd) * tau * (1.0 - decay));
                a = a_next;
                peak = peak.max(v);
            }
        }
        (peak, v, max_cmd)
    }

    /// The closed form of the prediction against an independent RK4 integration of the same
    /// transfer function's ODE (controllable canonical form), step 1e-4 s (RK4 error ~1e-14).
    #[test]
    fn predicted_overshoot_matches_ode_integration() {
        // (1.1, 0.5): tau = T exactly (triple pole); (1.10011, 0.5): just outside the switch
        // to the triple-pole form (1e-4 T), where the cancellation is largest.
        for &(tau, tau_c) in &[
            (0.2, 0.5),
            (0.1, 1.0),
            (0.3, 0.3),
            (1.1, 0.5),
            (1.10011, 0.5),
            (1.10005, 0.5),
            (0.0, 0.5),
        ] {
            let dt = 0.1;
            let t = 2.0 * (tau_c + dt / 2.0);
            // den = (tau s + 1)(T s + 1)^2 = d3 s^3 + d2 s^2 + d1 s + 1; num = n1 s + 1.
            let (d3, d2, d1) = (tau * t * t, t * t + 2.0 * tau * t, tau + 2.0 * t);
            let n1 = 2.0 * t + tau;
            let predicted = simc_predicted_overshoot(tau, tau_c, dt).unwrap();
            let mut peak = 0.0_f64;
            if tau > 0.0 {
                let f = |z: [f64; 3]| [z[1], z[2], (1.0 - z[0] - d1 * z[1] - d2 * z[2]) / d3];
                let mut z = [0.0; 3];
                let h = 1e-4;
                for _ in 0..(30.0 * t / h) as usize {
                    let add = |a: [f64; 3], b: [f64; 3], c: f64| {
                        [a[0] + c * b[0], a[1] + c * b[1], a[2] + c * b[2]]
                    };
                    let k1 = f(z);
                    let k2 = f(add(z, k1, h / 2.0));
                    let k3 = f(add(z, k2, h / 2.0));
                    let k4 = f(add(z, k3, h));
                    for i in 0..3 {
                        z[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
                    }
                    peak = peak.max(z[0] + n1 * z[1]);
                }
                // 1e-6: RK4 and the golden section are far more accurate; inside the switch
                // band (tau = 1.10005) the triple-pole form is off by O(|tau - T|) ~ 5e-5.
                let tol = if (tau - t).abs() < 1e-4 * t && tau != t {
                    1e-4
                } else {
                    1e-6
                };
                assert!(
                    (peak - 1.0 - predicted).abs() < tol,
                    "tau={tau}: {peak} {predicted}"
                );
            } else {
                // Closed form of (2T s + 1)/(T s + 1)^2: overshoot e^-2 at t = 2T.
                assert!((predicted - (-2f64).exp()).abs() < 1e-12);
            }
        }
    }

    /// The sampled loop tracks a set-point step with zero steady-state error (integral action;
    /// after 30 s the slowest closed-loop pole, time constant T = 1.1 s, has decayed by
    /// e^-27) and with the overshoot the SIMC rule predicts. Tolerances: at dt = 1 ms the
    /// sampled loop approaches the continuous one (hold delay 0.5 ms, filter 20 ms vs
    /// T = 1.0 s) and the overshoot must agree within 0.5 points; at dt = 0.1 s the hold
    /// (effective delay 50 ms) and the derivative filter (20 ms) cost about
    /// omega_c (theta + tf) = 0.07 rad of phase margin of a loop whose margin is
    /// atan(4) = 76 deg at crossover omega_c = 1/(tau_c + theta), so a few points: 3 points.
    #[test]
    fn step_response_has_zero_offset_and_predicted_overshoot() {
        let (k, tau, tau_c) = (1.0, 0.2, 0.5);
        for &(dt, tol) in &[(1e-3, 0.005), (0.1, 0.03)] {
            let mut pid = Pid::tune_simc(k, tau, tau_c, dt).unwrap();
            let reference = 1.0;
            let (peak, last, _) = simulate(&mut pid, k, tau, dt, reference, 30.0);
            assert!((last - reference).abs() < 1e-6, "dt={dt}: final {last}");
            let overshoot = (peak - reference) / reference;
            let predicted = simc_predicted_overshoot(tau, tau_c, dt).unwrap();
            assert!(
                (overshoot - predicted).abs() < tol,
                "dt={dt}: overshoot {overshoot} vs predicted {predicted}"
            );
        }
    }

    /// A 10 m/s step with the command limited to +-2 m/s^2 saturates for ~5 s. Without
    /// anti-windup the integral grows all that time and the speed overshoots by metres per
    /// second; back-calculation keeps the overshoot at most that of the unsaturated response
    /// scaled to the step (the linear prediction), as it leaves saturation with an integral
    /// close to the value that holds the output at its limit.
    #[test]
    fn anti_windup_limits_overshoot_under_saturation() {
        let (k, tau, tau_c, dt) = (1.0, 0.2, 0.5, 0.1);
        let reference = 10.0;
        let base = Pid::tune_simc(k, tau, tau_c, dt)
            .unwrap()
            .with_output_limits(-2.0, 2.0)
            .unwrap();
        let mut windup = base.clone().with_tracking_time(None).unwrap();
        let mut protected = base.clone();
        let (peak_w, last_w, max_w) = simulate(&mut windup, k, tau, dt, reference, 60.0);
        let (peak_p, last_p, max_p) = simulate(&mut protected, k, tau, dt, reference, 60.0);
        assert!(max_w <= 2.0 && max_p <= 2.0);
        assert!((last_w - reference).abs() < 1e-3 && (last_p - reference).abs() < 1e-3);
        let over_w = peak_w - reference;
        let over_p = peak_p - reference;
        let linear = simc_predicted_overshoot(tau, tau_c, dt).unwrap() * reference;
        assert!(
            over_p <= linear,
            "with anti-windup {over_p} m/s vs linear {linear}"
        );
        assert!(over_w > 2.0 * linear, "windup {over_w} m/s should be large");
        // The integral clamp alone also limits it (to at most the clamp's worth).
        let mut clamped = base
            .with_tracking_time(None)
            .unwrap()
            .with_integral_limits(-0.5, 0.5)
            .unwrap();
        let (peak_c, _, _) = simulate(&mut clamped, k, tau, dt, reference, 60.0);
        assert!(peak_c - reference < over_w);
    }

    #[test]
    fn non_finite_inputs_are_rejected_and_state_is_kept() {
        let mut pid = Pid::tune_simc(1.0, 0.2, 0.5, 0.1).unwrap();
        let mut twin = pid.clone();
        let u0 = pid.step(5.0, 4.0, 0.1).unwrap();
        assert_eq!(u0, twin.step(5.0, 4.0, 0.1).unwrap());
        for (r, y, dt) in [
            (f64::NAN, 4.0, 0.1),
            (5.0, f64::INFINITY, 0.1),
            (5.0, 4.0, 0.0),
            (5.0, 4.0, f64::NAN),
            (5.0, 4.0, -0.1),
        ] {
            assert!(matches!(
                pid.step(r, y, dt),
                Err(PidError::InvalidParameter { .. })
            ));
        }
        // Overflow to infinity is an error too, never an infinite or NaN command.
        assert_eq!(
            pid.step(f64::MAX, -f64::MAX, 0.1),
            Err(PidError::NonFiniteOutput)
        );
        // The rejected calls did not touch the state.
        assert_eq!(pid.step(5.0, 4.1, 0.1), twin.step(5.0, 4.1, 0.1));
        assert!(Pid::new(f64::NAN, 0.0, 0.0, 0.0).is_err());
        assert!(Pid::new(1.0, -1.0, 0.0, 0.0).is_err());
        assert!(Pid::tune_simc(1.0, 0.2, 0.0, 0.1).is_err());
        assert!(pid.clone().with_output_limits(1.0, -1.0).is_err());
        assert!(pid.clone().with_output_limits(f64::NAN, 1.0).is_err());
    }

    /// Derivative on the measurement: a set-point step gives no kick, the first output after a
    /// step is exactly kp e + I; a measurement ramp gives D -> -kd (slope) through the filter.
    #[test]
    fn derivative_acts_on_measurement_with_filter() {
        let mut pid = Pid::new(2.0, 0.0, 0.5, 0.05).unwrap();
        assert_eq!(pid.step(0.0, 0.0, 0.1).unwrap(), 0.0);
        assert_eq!(pid.step(1.0, 0.0, 0.1).unwrap(), 2.0);
        pid.reset();
        // y = 0.3 t, r = y: only D is active; steady state of the filter is -kd * 0.3.
        let mut u = 0.0;
        for i in 0..200 {
            let y = 0.3 * 0.01 * i as f64;
            u = pid.step(y, y, 0.01).unwrap();
        }
        assert!((u + 0.5 * 0.3).abs() < 1e-12, "{u}");
    }
}

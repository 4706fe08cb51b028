//! The episode summary as named info entries: the one mapping both front ends use (the Python
//! bindings' `info` dicts, the server's vector infos), so in-process and remote infos carry the
//! same keys.

use super::EpisodeSummary;

/// The value of one info entry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InfoValue<'a> {
    /// A real number.
    Float(f64),
    /// A count.
    Count(u64),
    /// A flag.
    Flag(bool),
    /// Text (front ends without strings may drop it).
    Text(&'a str),
    /// One value per bump.
    PerBump(&'a [f64]),
}

impl EpisodeSummary {
    /// The end-of-episode info entries, in a fixed order, each `(key, value)`; keys are the
    /// field names (units in their suffix). `traverse_time_s` is left out when the rear axle
    /// never left the last bump, `error_message` when the episode did not end on an error.
    pub fn info_entries(&self) -> Vec<(&'static str, InfoValue<'_>)> {
        use InfoValue::{Count, Flag, Float, PerBump, Text};
        let mut v = vec![
            (
                "bump_accel_peaks_m_per_s2",
                PerBump(&self.bump_accel_peaks_m_per_s2),
            ),
            (
                "mean_bump_accel_peak_m_per_s2",
                Float(self.mean_bump_accel_peak_m_per_s2),
            ),
            (
                "bump_displacement_peaks_m",
                PerBump(&self.bump_displacement_peaks_m),
            ),
            (
                "mean_bump_displacement_peak_m",
                Float(self.mean_bump_displacement_peak_m),
            ),
        ];
        if let Some(t) = self.traverse_time_s {
            v.push(("traverse_time_s", Float(t)));
        }
        v.extend([
            ("episode_time_s", Float(self.episode_time_s)),
            ("final_speed_m_per_s", Float(self.final_speed_m_per_s)),
            ("weighted_rms_m_per_s2", Float(self.weighted_rms_m_per_s2)),
            ("vdv_m_per_s1_75", Float(self.vdv_m_per_s1_75)),
            ("crest_factor", Float(self.crest_factor)),
            ("episode_return", Float(self.episode_return)),
            ("episode_length", Count(self.episode_length)),
            ("bump_height_m", Float(self.draw.bump_height_m)),
            ("bump_spacing_m", Float(self.draw.bump_spacing_m)),
            ("initial_speed_kmh", Float(self.draw.initial_speed_kmh)),
            ("error", Flag(self.error.is_some())),
        ]);
        if let Some(msg) = &self.error {
            v.push(("error_message", Text(msg)));
        }
        v
    }
}

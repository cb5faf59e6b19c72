//! Rows the executor produces: extracts, histograms, the job summary, stage events.
//!
//! Field names are the INTERFACE.md JSON keys, so the query layer can print them unchanged.
//! `None` is stored as SQL NULL and printed as JSON null ("where the quantity applies").

use serde::{Deserialize, Serialize};

macro_rules! extract_struct {
    ($($f:ident),* $(,)?) => {
        /// One data extract of a job at a cycle. Keyed by (job, cycle): re-sending the same
        /// cycle (after a resume) replaces the row instead of duplicating it.
        #[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
        pub struct Extract {
            /// Cycle number since the start of the job.
            pub cycle: u64,
            /// Index of the stage (in `JobSpec::stages`) the extract belongs to.
            pub stage: u32,
            $(pub $f: Option<f64>,)*
            /// Quasi-static criteria met at this extract.
            pub quasi_static: Option<bool>,
        }

        /// The REAL columns of `extracts`, in INTERFACE.md order.
        pub const EXTRACT_REAL_COLUMNS: &[&str] = &[$(stringify!($f)),*];

        impl Extract {
            /// The REAL values in [`EXTRACT_REAL_COLUMNS`] order.
            pub fn reals(&self) -> Vec<Option<f64>> {
                vec![$(self.$f),*]
            }

            /// Set a REAL column by name (used when reading rows back).
            pub fn set_real(&mut self, name: &str, v: Option<f64>) {
                match name {
                    $(stringify!($f) => self.$f = v,)*
                    _ => {}
                }
            }
        }
    };
}

extract_struct!(
    eps_n, eps_t, eps_w, sigma_11, sigma_22, sigma_12, sigma_n, sigma_t, theta_sigma, gamma, m_v,
    void_ratio, l0, f_n0, a, theta_a, b, theta_b, a_n, theta_f, a_t, theta_t, a_w, sigma_n_pred,
    sigma_t_pred, a_sigma_pred, sigma_n_hist, sigma_t_hist, err_sigma_n_pct, err_sigma_t_pct,
    err_a_sigma_pct, max_unbalanced_ratio, sigma_b_11, sigma_b_22, sigma_b_12, area, area_in,
    mean_unbalanced_ratio, gamma_all, inertial_number, damping_stress_ratio, kinetic_elastic,
);

/// One orientation bin of the contact histograms at an extract (the cycle is the extract's).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Histogram {
    pub bin: u32,
    /// Bin centre, radians in [0, 2π) or [0, π).
    pub theta: f64,
    /// Number of contact normals in the bin.
    pub count: u64,
    pub fn_mean: Option<f64>,
    pub ft_mean: Option<f64>,
    pub l_mean: Option<f64>,
}

/// Final results of a job, committed together with `status = done`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct JobSummary {
    /// Peak macroscopic friction angle, degrees.
    pub phi_max_deg: Option<f64>,
    /// Steady-state (large-strain) friction angle, degrees.
    pub phi_inf_deg: Option<f64>,
    /// Standard error of φ_∞ (batch means over the window), degrees.
    pub phi_inf_se_deg: Option<f64>,
    /// Steady-state coordination number by DISC's count (discs carrying no load left out).
    pub gamma_inf: Option<f64>,
    /// … over every interior disc.
    pub gamma_inf_all: Option<f64>,
    pub e_inf: Option<f64>,
    pub a_inf: Option<f64>,
    pub a_n_inf: Option<f64>,
    pub a_t_inf: Option<f64>,
    /// The steady interval the ∞ values were averaged over.
    pub eps_t_from: Option<f64>,
    pub eps_t_to: Option<f64>,
    pub cycle_from: Option<u64>,
    pub cycle_to: Option<u64>,
    /// εt of the last stage's peak stress ratio (the window starts past it).
    pub eps_t_peak: Option<f64>,
    /// Why there is no steady state (null when there is one).
    pub steady_note: Option<String>,
}

/// A stage started (`end_cycle: None`) or ended. Upserted by (job, index).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct StageEvent {
    pub index: u32,
    pub name: String,
    pub start_cycle: u64,
    pub end_cycle: Option<u64>,
    /// Which end condition fired (`eps_t`, `cycles`, `steady_state`, …).
    pub end_reason: Option<String>,
}

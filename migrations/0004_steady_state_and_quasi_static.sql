-- Issue 9: trustworthy steady states and quasi-static indicators.
--
-- Extracts: `gamma` is now DISC's coordination number (discs that carry no loaded contact left
-- out); the old value, over every interior disc, is `gamma_all`. Rows stored by older builds
-- had only the old value: it moves to `gamma_all` and their `gamma` becomes NULL (unknown),
-- so no stored number changes its meaning silently.
ALTER TABLE extracts ADD COLUMN gamma_all REAL;
UPDATE extracts SET gamma_all = gamma, gamma = NULL;
-- Inertial number I = ε̇t d̄ √(ρ/|σn|), global damping's body-force stress (largest principal
-- value over |σn|), kinetic over elastic energy.
ALTER TABLE extracts ADD COLUMN inertial_number REAL;
ALTER TABLE extracts ADD COLUMN damping_stress_ratio REAL;
ALTER TABLE extracts ADD COLUMN kinetic_elastic REAL;

-- Summaries: the standard error of φ_∞, γ_∞ over every interior disc beside DISC's count (the
-- old gamma_inf was over every interior disc: moved the same way), the εt of the peak the
-- window starts after, and why there is no steady state when there is none.
ALTER TABLE job_summaries ADD COLUMN phi_inf_se_deg REAL;
ALTER TABLE job_summaries ADD COLUMN gamma_inf_all REAL;
UPDATE job_summaries SET gamma_inf_all = gamma_inf, gamma_inf = NULL;
ALTER TABLE job_summaries ADD COLUMN eps_t_peak REAL;
ALTER TABLE job_summaries ADD COLUMN steady_note TEXT;

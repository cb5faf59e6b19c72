-- The boundary-force stress (2.5) beside the contact stress (4.16) at every extract, and the two
-- areas: the boundary polygon's V (void ratio, strain) and V_in, the polygon inset by the
-- boundary discs' mean radius, over which (4.16) and the contact density are averaged.
ALTER TABLE extracts ADD COLUMN sigma_b_11 REAL;
ALTER TABLE extracts ADD COLUMN sigma_b_22 REAL;
ALTER TABLE extracts ADD COLUMN sigma_b_12 REAL;
ALTER TABLE extracts ADD COLUMN area REAL;
ALTER TABLE extracts ADD COLUMN area_in REAL;

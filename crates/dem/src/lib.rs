//! DEM engine.

//! Campaign runner (issues 3, 5): being written.

//! Contact-vector analysis (issue 4): being written.

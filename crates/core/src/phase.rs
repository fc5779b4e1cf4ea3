//! Time-invariant gait phase (paper §3.1, DESIGN.md §3.1). (Being written.)

//! Phase binning and per-cycle characteristics (paper §3.2, DESIGN.md §3.2). (Being written.)

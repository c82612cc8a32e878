//! Short-range pair sums (being written).

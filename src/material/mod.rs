//! Wall energy density W(C, K) from REBO-II by the exponential Cauchy-Born rule.

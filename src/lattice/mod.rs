//! Graphene lattice geometry and the exponential Cauchy-Born map.

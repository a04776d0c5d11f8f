//! Numerical engines that know nothing of rods: sparse symmetric factorisation, Newton.

//! Rods joined by rotational joints (MATH.md §4–§6): joint kinematics, the DOF layout, the
//! average-angle change of variables and the joint-angle barrier.

pub mod average_angle;
pub mod barrier;
pub mod dofs;
pub mod joint;

//! Rods joined by rotational joints (docs/design/MATH.md §4–§6): joint kinematics, the DOF layout,
//! the terminal-edge elimination, the linkage energy with its gradient and fixed-pattern Hessian,
//! the average-angle change of variables, the joint-angle barrier and surface attraction.

pub mod attraction;
pub mod average;
pub mod average_angle;
pub mod barrier;
pub mod construct;
pub mod dofs;
pub mod dual;
pub mod flat_design;
pub mod joint;
pub mod model;
pub mod problem;
pub mod terminal;

pub use attraction::{Attraction, AttractionParams};
pub use average::AverageAngleSystem;
pub use construct::{flat_joint_frames, linkage_from_flat_design, JointFrame, RestLengthMap};
pub use model::{EnergyBreakdown, Linkage, LinkageError, SectionData, Segment};
pub use problem::{LinkageProblem, SolveMode};
pub use terminal::SegmentEnd;

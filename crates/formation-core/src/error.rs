//! Typed errors for invalid formations and parameters; each names the bad item.

use thiserror::Error;

/// Why a formation or a parameter set was rejected. Every variant names the offending
/// item (index, field, value) so that a user can find it in their scenario file.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum FormationError {
    /// Fewer than three robots: no planar shape to hold.
    #[error("a formation needs at least 3 robots, got {0}")]
    TooFewRobots(usize),
    /// A vertex coordinate is NaN or infinite.
    #[error("vertex {index} has a non-finite coordinate ({x}, {y})")]
    NonFiniteVertex {
        /// Vertex index.
        index: usize,
        /// x coordinate as given.
        x: f64,
        /// y coordinate as given.
        y: f64,
    },
    /// Two vertices coincide, so the distance between them is zero.
    #[error("vertices {i} and {j} coincide (distance {distance} m)")]
    CoincidentVertices {
        /// First vertex.
        i: usize,
        /// Second vertex.
        j: usize,
        /// Their distance.
        distance: f64,
    },
    /// The distance matrix is not square.
    #[error("distance matrix row {row} has {len} entries, expected {expected}")]
    NotSquare {
        /// Row index.
        row: usize,
        /// Its length.
        len: usize,
        /// Number of rows.
        expected: usize,
    },
    /// A distance is negative, NaN or infinite.
    #[error("distance [{i}][{j}] = {value} is not a finite non-negative number")]
    BadDistance {
        /// Row.
        i: usize,
        /// Column.
        j: usize,
        /// Value as given.
        value: f64,
    },
    /// A diagonal entry is not zero.
    #[error("distance [{i}][{i}] = {value} must be 0 (a robot's distance to itself)")]
    NonZeroDiagonal {
        /// Index.
        i: usize,
        /// Value as given.
        value: f64,
    },
    /// `D[i][j]` differs from `D[j][i]`.
    #[error("distance matrix is not symmetric: [{i}][{j}] = {a} but [{j}][{i}] = {b}")]
    NotSymmetric {
        /// Row.
        i: usize,
        /// Column.
        j: usize,
        /// `D[i][j]`.
        a: f64,
        /// `D[j][i]`.
        b: f64,
    },
    /// The distances cannot be those of points in the plane.
    #[error(
        "distances are not realizable in the plane: {reason} (largest mismatch at [{i}][{j}]: wanted {wanted} m, best planar fit {got} m)"
    )]
    NotPlanar {
        /// What the multidimensional scaling test found.
        reason: String,
        /// Row of the worst entry.
        i: usize,
        /// Column of the worst entry.
        j: usize,
        /// Requested distance.
        wanted: f64,
        /// Distance in the best planar embedding.
        got: f64,
    },
    /// The scale S is not a finite positive number.
    #[error("scale = {0} must be a finite number > 0")]
    BadScale(f64),
    /// An edge names a robot that does not exist, or joins a robot to itself.
    #[error("edge #{index} ({i}, {j}) is invalid for {n} robots")]
    BadEdge {
        /// Position in the edge list.
        index: usize,
        /// First end.
        i: usize,
        /// Second end.
        j: usize,
        /// Number of robots.
        n: usize,
    },
    /// The same edge appears twice.
    #[error("edge ({i}, {j}) appears more than once")]
    DuplicateEdge {
        /// First end.
        i: usize,
        /// Second end.
        j: usize,
    },
    /// A robot has no edge, so it can never know where to go.
    #[error("robot {0} has no edge in the sensing graph")]
    IsolatedRobot(usize),
    /// A numeric parameter is out of range.
    #[error("{field} = {value} is invalid: {reason}")]
    BadParameter {
        /// Field name as in the scenario file.
        field: &'static str,
        /// Value as given.
        value: f64,
        /// What is expected.
        reason: &'static str,
    },
}

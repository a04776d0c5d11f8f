//! Symmetry reducers for the design optimisation (docs/design/MATH.md §8.7): an affine map
//! `q = S·r + b` from reduced variables `r` to the full design vector `q` of a [`PlanarDesign`]
//! (§1.2: joint xy, then the perpendicular offsets), with `S` a constant sparse matrix. The
//! optimiser works on `r`; gradients are pulled back with `dJ/dr = Sᵀ dJ/dq`.
//!
//! Construction **(our choice)**. A symmetry is a finite cyclic group of planar isometries about a
//! centre `o`: the identity ([`Symmetry::None`]), the rotations by `2πk/N` ([`Symmetry::Radial`]),
//! or the identity and one reflection ([`Symmetry::Mirror`]). For every group element `g` with
//! linear part `M` the joint permutation `π_g` is found by geometry: `o + M(c_j − o)` must lie
//! within the tolerance of exactly one joint. The permutations must compose like the group.
//!
//! * Joints: one representative per orbit, the lowest index. A representative whose stabiliser
//!   is non-trivial is confined to the fixed set of the stabiliser: a joint on the mirror line
//!   keeps one DOF (its coordinate along the line direction `u`, `c = u·s + (I − uuᵀ)o`), a joint
//!   at the centre of a rotation keeps none (`c = o`). Its reduced variables are the absolute
//!   coordinates `r = Bᵀ c` (`B` an orthonormal basis of the fixed directions), so a free
//!   representative has `S = I`, `b = 0`, and an orbit member `c_j = o + M(c_rep − o)` has the
//!   block `M·B` and `b = M(I − BBᵀ)o + (I − M)o` (= `(I − M)o` for a free representative).
//! * Offsets: a segment `s` from joint `a` to `b` maps to the segment of the same family joining
//!   `π(a)` and `π(b)` (same number of interior control points required). With `d = det M`
//!   (+1 rotation, −1 reflection): traversed from `π(a)` to `π(b)`, `o'_m = d·o_m`; traversed
//!   the other way, `o'_{n−1−m} = −d·o_m` (the left normal flips with the traversal and `λ → 1 − λ`).
//!   So rotations copy offsets, or reverse and negate them; reflections negate them, or reverse
//!   them. All these relations `o_i = ±o_j` are merged into classes (union–find with parity);
//!   each class is one reduced variable (its lowest offset index is the representative), and a
//!   class whose relations imply `o_i = −o_i` is forced to zero and has no variable. Cases in a
//!   regular grid mirrored about its middle line: a segment crossing the line maps onto itself
//!   reversed, `o_m = o_{n−1−m}` (the middle offset of an odd count stays free); a segment lying
//!   on the line maps onto itself in the same direction, `o_m = −o_m`, so its offsets are zero.
//!
//! Every row of `S` belongs to exactly one orbit or class and the blocks are orthogonal, so `SᵀS`
//! is diagonal (orbit or class sizes) and the least-squares projection [`SymmetryReducer::reduce`]
//! is `r = (SᵀS)⁻¹Sᵀ(q − b)`: for these groups it equals the group average of `q`.

use std::collections::HashMap;

use thiserror::Error;

use crate::geom::network::{CurveNetwork, NetworkError, PlanarDesign};

/// Which symmetry to impose on a design.
#[derive(Clone, Debug, PartialEq, Default)]
pub enum Symmetry {
    /// No reduction: `S = I`, `b = 0`.
    #[default]
    None,
    /// `N`-fold rotational symmetry about `centre` (default: the centroid of the joints).
    Radial {
        order: usize,
        centre: Option<[f64; 2]>,
    },
    /// Reflection about the line through `centre` (default: the centroid of the joints) with
    /// direction `direction` (need not be unit; default `+x`, i.e. the horizontal line through the
    /// centre, which maps `(x, y)` to `(x, 2·o_y − y)`).
    Mirror {
        centre: Option<[f64; 2]>,
        direction: Option<[f64; 2]>,
    },
}

/// Options of the reducer construction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReduceOptions {
    /// Tolerance for matching a joint's image to a joint, relative to the diagonal of the joints'
    /// bounding box. The default 10⁻³ accepts the torus reference layout (symmetric to 0.011 on a
    /// diagonal of ~85, i.e. 1.3·10⁻⁴) while staying far below the joint spacing of any
    /// practical layout.
    pub tolerance: f64,
}

impl Default for ReduceOptions {
    fn default() -> Self {
        ReduceOptions { tolerance: 1e-3 }
    }
}

/// Why a reducer could not be built or applied.
#[derive(Debug, Error, PartialEq)]
pub enum ReduceError {
    #[error("radial symmetry order must be at least 1, got {order}")]
    InvalidOrder { order: usize },
    #[error("symmetry centre ({x}, {y}) is not finite")]
    InvalidCentre { x: f64, y: f64 },
    #[error("mirror direction ({x}, {y}) is zero or not finite")]
    InvalidDirection { x: f64, y: f64 },
    #[error("matching tolerance {tolerance} is not a non-negative finite number")]
    InvalidTolerance { tolerance: f64 },
    #[error("invalid design: {0}")]
    Network(#[from] NetworkError),
    #[error("design vector has {given} entries, the network needs n_q = {expected}")]
    DesignLength { given: usize, expected: usize },
    #[error(
        "joint {joint} has no image under {element}: its image ({x:.6}, {y:.6}) is {distance:.3e} \
         from the nearest joint {nearest}, tolerance {tolerance:.3e}; the layout is not symmetric"
    )]
    NoImage {
        joint: usize,
        element: String,
        x: f64,
        y: f64,
        nearest: usize,
        distance: f64,
        tolerance: f64,
    },
    #[error(
        "the image of joint {joint} under {element} is within the tolerance {tolerance:.3e} of \
         joints {first} and {second}; lower the tolerance"
    )]
    AmbiguousImage {
        joint: usize,
        element: String,
        first: usize,
        second: usize,
        tolerance: f64,
    },
    #[error("inconsistent orbit of joint {joint} under {element}: {reason}")]
    InconsistentOrbit {
        joint: usize,
        element: String,
        reason: String,
    },
    #[error(
        "segment {segment} (joints {start}→{end}) has no image under {element}: no segment of \
         its family joins joints {image_start} and {image_end}"
    )]
    SegmentNoImage {
        segment: usize,
        element: String,
        start: usize,
        end: usize,
        image_start: usize,
        image_end: usize,
    },
    #[error("segment {segment} has {count} image segments of its family under {element}")]
    AmbiguousSegment {
        segment: usize,
        element: String,
        count: usize,
    },
    #[error(
        "segment {segment} has {count} interior control points but its image {image} under \
         {element} has {image_count}"
    )]
    ControlPointMismatch {
        segment: usize,
        image: usize,
        element: String,
        count: usize,
        image_count: usize,
    },
    #[error("{what} has {given} entries, expected {expected}")]
    VectorLength {
        what: &'static str,
        given: usize,
        expected: usize,
    },
}

/// Largest deviation of a design vector from its symmetric projection, for the joint
/// coordinates and the offsets separately (0 for an empty block).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Asymmetry {
    pub joints: f64,
    pub offsets: f64,
}

/// The affine map `q = S·r + b` of a symmetric reduced representation (module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct SymmetryReducer {
    num_joints: usize,
    n_r: usize,
    /// CSR of `S` (`n_q` rows): row `i` occupies `row_ptr[i]..row_ptr[i+1]`.
    row_ptr: Vec<usize>,
    col_idx: Vec<usize>,
    values: Vec<f64>,
    b: Vec<f64>,
    /// Diagonal of `SᵀS`.
    col_norm2: Vec<f64>,
    centre: [f64; 2],
    joint_rep: Vec<usize>,
}

/// One element of the (cyclic) symmetry group: `x ↦ o + m(x − o)`.
#[derive(Clone, Copy, Debug)]
struct Element {
    m: [[f64; 2]; 2],
}

impl Element {
    fn apply(&self, o: [f64; 2], p: [f64; 2]) -> [f64; 2] {
        let d = [p[0] - o[0], p[1] - o[1]];
        [
            o[0] + self.m[0][0] * d[0] + self.m[0][1] * d[1],
            o[1] + self.m[1][0] * d[0] + self.m[1][1] * d[1],
        ]
    }

    fn det(&self) -> f64 {
        self.m[0][0] * self.m[1][1] - self.m[0][1] * self.m[1][0]
    }
}

/// Offsets related by `o_i = ±o_j`: union–find with the sign relative to the parent.
struct SignedUnion {
    parent: Vec<usize>,
    sign: Vec<f64>,
    zero: Vec<bool>,
}

impl SignedUnion {
    fn new(n: usize) -> Self {
        SignedUnion {
            parent: (0..n).collect(),
            sign: vec![1.0; n],
            zero: vec![false; n],
        }
    }

    /// Root of `i` and the sign `σ` with `o_i = σ·o_root`.
    fn find(&mut self, i: usize) -> (usize, f64) {
        let mut path = Vec::new();
        let mut r = i;
        while self.parent[r] != r {
            path.push(r);
            r = self.parent[r];
        }
        // Compress: walk the path from the root side, accumulating signs.
        let mut acc = 1.0;
        for &v in path.iter().rev() {
            acc *= self.sign[v];
            self.sign[v] = acc;
            self.parent[v] = r;
        }
        (r, if path.is_empty() { 1.0 } else { self.sign[i] })
    }

    /// Records `o_i = s·o_j`.
    fn relate(&mut self, i: usize, j: usize, s: f64) {
        let (ri, si) = self.find(i);
        let (rj, sj) = self.find(j);
        // o_ri = si·o_i = si·s·o_j = si·s·sj·o_rj.
        let rel = si * s * sj;
        if ri == rj {
            if rel < 0.0 {
                self.zero[ri] = true;
            }
            return;
        }
        // Keep the lower index as the root.
        let (lo, hi) = if ri < rj { (ri, rj) } else { (rj, ri) };
        self.parent[hi] = lo;
        self.sign[hi] = rel;
        self.zero[lo] = self.zero[lo] || self.zero[hi];
    }
}

/// Sorted-by-x index of the joints for tolerance queries.
struct Locator {
    order: Vec<usize>,
    xs: Vec<f64>,
}

impl Locator {
    fn new(xy: &[[f64; 2]]) -> Self {
        let mut order: Vec<usize> = (0..xy.len()).collect();
        order.sort_by(|&a, &b| xy[a][0].total_cmp(&xy[b][0]).then(a.cmp(&b)));
        let xs = order.iter().map(|&i| xy[i][0]).collect();
        Locator { order, xs }
    }

    /// All joints within `tol` of `p`, nearest first (ties by index).
    fn within(&self, xy: &[[f64; 2]], p: [f64; 2], tol: f64) -> Vec<(f64, usize)> {
        let lo = self.xs.partition_point(|&x| x < p[0] - tol);
        let mut hits: Vec<(f64, usize)> = self.order[lo..]
            .iter()
            .take_while(|&&i| xy[i][0] <= p[0] + tol)
            .map(|&i| (dist(xy[i], p), i))
            .filter(|&(d, _)| d <= tol)
            .collect();
        hits.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        hits
    }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

impl SymmetryReducer {
    /// Builds the reducer of `symmetry` for the topology and joint positions of `design`, with
    /// the default [`ReduceOptions`].
    pub fn new(design: &PlanarDesign, symmetry: &Symmetry) -> Result<Self, ReduceError> {
        Self::with_options(design, symmetry, &ReduceOptions::default())
    }

    /// Builds the reducer; the joint positions of `design.q` define the joint orbits, its offsets
    /// are not used.
    pub fn with_options(
        design: &PlanarDesign,
        symmetry: &Symmetry,
        options: &ReduceOptions,
    ) -> Result<Self, ReduceError> {
        let net = &design.network;
        net.validate()?;
        let n_q = net.num_design_vars();
        if design.q.len() != n_q {
            return Err(ReduceError::DesignLength {
                given: design.q.len(),
                expected: n_q,
            });
        }
        if !(options.tolerance >= 0.0 && options.tolerance.is_finite()) {
            return Err(ReduceError::InvalidTolerance {
                tolerance: options.tolerance,
            });
        }
        let nj = net.num_joints;
        let xy: Vec<[f64; 2]> = (0..nj).map(|j| design.joint_xy(j)).collect();
        let group = group(symmetry, &xy)?;
        let tol = options.tolerance * bounding_box_diagonal(&xy);
        let perms = joint_permutations(&xy, &group, tol)?;
        check_group(&perms, &group.names)?;
        let mut orbits = joint_orbits(&group.elements, &perms, nj);
        let offsets = offset_classes(net, &group, &perms, &mut orbits.n_r)?;
        Ok(assemble(
            group.centre,
            &group.elements,
            orbits,
            offsets,
            n_q,
        ))
    }

    /// Number of reduced variables.
    pub fn n_r(&self) -> usize {
        self.n_r
    }

    /// Number of full design variables.
    pub fn n_q(&self) -> usize {
        self.b.len()
    }

    /// The symmetry centre actually used (the joints' centroid unless given).
    pub fn centre(&self) -> [f64; 2] {
        self.centre
    }

    /// Representative (lowest index) of the orbit of joint `j`, or `None` if out of range.
    pub fn joint_representative(&self, j: usize) -> Option<usize> {
        self.joint_rep.get(j).copied()
    }

    /// The constant part `b` of `q = S·r + b`.
    pub fn shift(&self) -> &[f64] {
        &self.b
    }

    /// The entries `(row, col, value)` of `S`, row by row.
    pub fn entries(&self) -> impl Iterator<Item = (usize, usize, f64)> + '_ {
        (0..self.n_q()).flat_map(move |i| {
            (self.row_ptr[i]..self.row_ptr[i + 1])
                .map(move |k| (i, self.col_idx[k], self.values[k]))
        })
    }

    fn check_len(what: &'static str, v: &[f64], expected: usize) -> Result<(), ReduceError> {
        if v.len() != expected {
            return Err(ReduceError::VectorLength {
                what,
                given: v.len(),
                expected,
            });
        }
        Ok(())
    }

    /// The linear part only: `dq = S·dr` (a direction in reduced variables as a direction in `q`).
    pub fn apply_linear(&self, dr: &[f64]) -> Result<Vec<f64>, ReduceError> {
        Self::check_len("reduced vector", dr, self.n_r)?;
        Ok((0..self.n_q())
            .map(|i| {
                (self.row_ptr[i]..self.row_ptr[i + 1])
                    .map(|k| self.values[k] * dr[self.col_idx[k]])
                    .sum()
            })
            .collect())
    }

    /// `q = S·r + b`.
    pub fn expand(&self, r: &[f64]) -> Result<Vec<f64>, ReduceError> {
        let mut q = self.apply_linear(r)?;
        for (qi, bi) in q.iter_mut().zip(&self.b) {
            *qi += bi;
        }
        Ok(q)
    }

    /// `dr = Sᵀ·dq` (the chain rule for gradients, §8.7).
    pub fn pull_back(&self, dq: &[f64]) -> Result<Vec<f64>, ReduceError> {
        Self::check_len("design gradient", dq, self.n_q())?;
        let mut dr = vec![0.0; self.n_r];
        for (i, &g) in dq.iter().enumerate() {
            for k in self.row_ptr[i]..self.row_ptr[i + 1] {
                dr[self.col_idx[k]] += self.values[k] * g;
            }
        }
        Ok(dr)
    }

    /// Least-squares projection onto the symmetric subspace: `r = argmin |S·r + b − q|`
    /// `= (SᵀS)⁻¹Sᵀ(q − b)` (`SᵀS` is diagonal, module docs).
    pub fn reduce(&self, q: &[f64]) -> Result<Vec<f64>, ReduceError> {
        Self::check_len("design vector", q, self.n_q())?;
        let d: Vec<f64> = q.iter().zip(&self.b).map(|(qi, bi)| qi - bi).collect();
        let mut r = self.pull_back(&d)?;
        for (ri, n2) in r.iter_mut().zip(&self.col_norm2) {
            *ri /= n2;
        }
        Ok(r)
    }

    /// `max |S·reduce(q) + b − q|` over the joint coordinates and over the offsets.
    pub fn asymmetry(&self, q: &[f64]) -> Result<Asymmetry, ReduceError> {
        let p = self.expand(&self.reduce(q)?)?;
        let max_dev = |range: std::ops::Range<usize>| {
            range.map(|i| (p[i] - q[i]).abs()).fold(0.0_f64, f64::max)
        };
        let nj2 = 2 * self.num_joints;
        Ok(Asymmetry {
            joints: max_dev(0..nj2),
            offsets: max_dev(nj2..q.len()),
        })
    }
}

/// Joint orbits: for every joint its representative and the group element reaching it from
/// there; for every representative the basis of its fixed directions and its first reduced
/// column.
struct JointOrbits {
    rep: Vec<usize>,
    elem: Vec<usize>,
    basis: Vec<Vec<[f64; 2]>>,
    first_col: Vec<usize>,
    /// Reduced columns allotted so far (joints, then offset classes).
    n_r: usize,
}

/// The offset classes (union–find with parity) and the reduced column of every class root
/// (`usize::MAX` for non-roots and classes forced to zero).
struct OffsetClasses {
    classes: SignedUnion,
    col: Vec<usize>,
}

/// The bounding-box diagonal of the joints, which sets the absolute tolerance (0 without
/// joints).
fn bounding_box_diagonal(xy: &[[f64; 2]]) -> f64 {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in xy {
        for a in 0..2 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    if !xy.is_empty() {
        dist(lo, hi)
    } else {
        0.0
    }
}

/// The joint permutation of every group element (the identity first): the image of each
/// joint must lie within `tol` of exactly one joint.
fn joint_permutations(
    xy: &[[f64; 2]],
    group: &Group,
    tol: f64,
) -> Result<Vec<Vec<usize>>, ReduceError> {
    let (centre, elements, names) = (group.centre, &group.elements, &group.names);
    let nj = xy.len();
    let locator = Locator::new(xy);
    let mut perms: Vec<Vec<usize>> = vec![(0..nj).collect()];
    for (k, g) in elements.iter().enumerate().skip(1) {
        let mut perm = Vec::with_capacity(nj);
        for (j, &p) in xy.iter().enumerate() {
            let img = g.apply(centre, p);
            let hits = locator.within(xy, img, tol);
            match hits.as_slice() {
                [] => {
                    let (distance, nearest) = xy
                        .iter()
                        .enumerate()
                        .map(|(i, &c)| (dist(c, img), i))
                        .min_by(|a, b| a.0.total_cmp(&b.0))
                        .unwrap_or((f64::INFINITY, j));
                    return Err(ReduceError::NoImage {
                        joint: j,
                        element: names[k].clone(),
                        x: img[0],
                        y: img[1],
                        nearest,
                        distance,
                        tolerance: tol,
                    });
                }
                [(_, i)] => perm.push(*i),
                [(_, a), (_, b), ..] => {
                    return Err(ReduceError::AmbiguousImage {
                        joint: j,
                        element: names[k].clone(),
                        first: *a,
                        second: *b,
                        tolerance: tol,
                    })
                }
            }
        }
        perms.push(perm);
    }
    Ok(perms)
}

/// Joint orbits: representative (lowest index), group element reaching each member,
/// and the fixed-direction basis of each representative's stabiliser with its reduced columns.
fn joint_orbits(elements: &[Element], perms: &[Vec<usize>], nj: usize) -> JointOrbits {
    let order = elements.len();
    let mut joint_rep = vec![usize::MAX; nj];
    let mut joint_elem = vec![0usize; nj];
    for j in 0..nj {
        if joint_rep[j] != usize::MAX {
            continue;
        }
        for (k, perm) in perms.iter().enumerate() {
            let i = perm[j];
            if joint_rep[i] == usize::MAX {
                joint_rep[i] = j;
                joint_elem[i] = k;
            }
        }
    }
    // Basis of the fixed directions of each representative, and its reduced columns.
    let mut basis: Vec<Vec<[f64; 2]>> = vec![Vec::new(); nj];
    let mut first_col = vec![0usize; nj];
    let mut n_r = 0;
    for j in 0..nj {
        if joint_rep[j] != j {
            continue;
        }
        let stab: Vec<&Element> = (0..order)
            .filter(|&k| perms[k][j] == j)
            .map(|k| &elements[k])
            .collect();
        basis[j] = fixed_basis(&stab);
        first_col[j] = n_r;
        n_r += basis[j].len();
    }
    JointOrbits {
        rep: joint_rep,
        elem: joint_elem,
        basis,
        first_col,
        n_r,
    }
}

/// Offset classes: every group element maps each segment onto the segment of the same family
/// joining the image joints, relating their offsets with the sign of §8.7; each class not
/// forced to zero gets the next reduced column (counted on in `n_r`).
fn offset_classes(
    net: &CurveNetwork,
    group: &Group,
    perms: &[Vec<usize>],
    n_r: &mut usize,
) -> Result<OffsetClasses, ReduceError> {
    let (elements, names) = (&group.elements, &group.names);
    let segs = net.segments();
    let mut by_pair: HashMap<(usize, usize), Vec<usize>> = HashMap::new();
    for (s, seg) in segs.iter().enumerate() {
        let key = (
            seg.start_joint.min(seg.end_joint),
            seg.start_joint.max(seg.end_joint),
        );
        by_pair.entry(key).or_default().push(s);
    }
    let n_off = net.num_offsets();
    let mut classes = SignedUnion::new(n_off);
    for (k, g) in elements.iter().enumerate().skip(1) {
        let d = g.det().signum();
        for (s, seg) in segs.iter().enumerate() {
            let family = net.curves[seg.curve].family;
            let (pa, pb) = (perms[k][seg.start_joint], perms[k][seg.end_joint]);
            let images: Vec<usize> = by_pair
                .get(&(pa.min(pb), pa.max(pb)))
                .map(|v| {
                    v.iter()
                        .copied()
                        .filter(|&t| net.curves[segs[t].curve].family == family)
                        .collect()
                })
                .unwrap_or_default();
            let t = match images.as_slice() {
                [t] => *t,
                [] => {
                    return Err(ReduceError::SegmentNoImage {
                        segment: s,
                        element: names[k].clone(),
                        start: seg.start_joint,
                        end: seg.end_joint,
                        image_start: pa,
                        image_end: pb,
                    })
                }
                _ => {
                    return Err(ReduceError::AmbiguousSegment {
                        segment: s,
                        element: names[k].clone(),
                        count: images.len(),
                    })
                }
            };
            let n = seg.num_offsets;
            if segs[t].num_offsets != n {
                return Err(ReduceError::ControlPointMismatch {
                    segment: s,
                    image: t,
                    element: names[k].clone(),
                    count: n,
                    image_count: segs[t].num_offsets,
                });
            }
            let same_direction = segs[t].start_joint == pa;
            for m in 0..n {
                let from = seg.first_offset + m;
                if same_direction {
                    classes.relate(segs[t].first_offset + m, from, d);
                } else {
                    classes.relate(segs[t].first_offset + n - 1 - m, from, -d);
                }
            }
        }
    }
    let mut class_col = vec![usize::MAX; n_off];
    for (i, col) in class_col.iter_mut().enumerate() {
        let (root, _) = classes.find(i);
        if root == i && !classes.zero[i] {
            *col = *n_r;
            *n_r += 1;
        }
    }
    Ok(OffsetClasses {
        classes,
        col: class_col,
    })
}

/// Assembles `S` (CSR) and `b`: joint rows `c_j = o + M(c_rep − o)` with the representative's
/// fixed point, then one ±1 entry per offset row in its class column.
fn assemble(
    centre: [f64; 2],
    elements: &[Element],
    orbits: JointOrbits,
    offsets: OffsetClasses,
    n_q: usize,
) -> SymmetryReducer {
    let nj = orbits.rep.len();
    let n_r = orbits.n_r;
    let OffsetClasses {
        mut classes,
        col: class_col,
    } = offsets;
    let n_off = class_col.len();
    let mut row_ptr = Vec::with_capacity(n_q + 1);
    let mut col_idx = Vec::new();
    let mut values = Vec::new();
    let mut b = vec![0.0; n_q];
    row_ptr.push(0);
    for j in 0..nj {
        let rep = orbits.rep[j];
        let g = &elements[orbits.elem[j]];
        let bas = &orbits.basis[rep];
        // Fixed point of the representative: (I − BBᵀ)o, then c_j = o + M(c_rep − o).
        let mut fixed = centre;
        for u in bas {
            let dot = u[0] * centre[0] + u[1] * centre[1];
            fixed[0] -= dot * u[0];
            fixed[1] -= dot * u[1];
        }
        let shift = g.apply(centre, fixed);
        for a in 0..2 {
            for (c, u) in bas.iter().enumerate() {
                let v = g.m[a][0] * u[0] + g.m[a][1] * u[1];
                if v != 0.0 {
                    col_idx.push(orbits.first_col[rep] + c);
                    values.push(v);
                }
            }
            b[2 * j + a] = shift[a];
            row_ptr.push(col_idx.len());
        }
    }
    for i in 0..n_off {
        let (root, sign) = classes.find(i);
        if class_col[root] != usize::MAX {
            col_idx.push(class_col[root]);
            values.push(sign);
        }
        row_ptr.push(col_idx.len());
    }
    let mut col_norm2 = vec![0.0; n_r];
    for (&c, &v) in col_idx.iter().zip(&values) {
        col_norm2[c] += v * v;
    }
    SymmetryReducer {
        num_joints: nj,
        n_r,
        row_ptr,
        col_idx,
        values,
        b,
        col_norm2,
        centre,
        joint_rep: orbits.rep,
    }
}

/// The symmetry group about its centre: elements (identity first, then the powers of the
/// generator) and their names for error messages.
struct Group {
    centre: [f64; 2],
    elements: Vec<Element>,
    names: Vec<String>,
}

fn group(symmetry: &Symmetry, xy: &[[f64; 2]]) -> Result<Group, ReduceError> {
    let identity = Element {
        m: [[1.0, 0.0], [0.0, 1.0]],
    };
    let centroid = || {
        let n = xy.len().max(1) as f64;
        [
            xy.iter().map(|p| p[0]).sum::<f64>() / n,
            xy.iter().map(|p| p[1]).sum::<f64>() / n,
        ]
    };
    let pick_centre = |c: &Option<[f64; 2]>| -> Result<[f64; 2], ReduceError> {
        let c = c.unwrap_or_else(centroid);
        if !(c[0].is_finite() && c[1].is_finite()) {
            return Err(ReduceError::InvalidCentre { x: c[0], y: c[1] });
        }
        Ok(c)
    };
    match symmetry {
        Symmetry::None => Ok(Group {
            centre: centroid(),
            elements: vec![identity],
            names: vec!["the identity".into()],
        }),
        Symmetry::Radial { order, centre } => {
            if *order == 0 {
                return Err(ReduceError::InvalidOrder { order: 0 });
            }
            let c = pick_centre(centre)?;
            let mut elements = Vec::with_capacity(*order);
            let mut names = Vec::with_capacity(*order);
            for k in 0..*order {
                let phi = 2.0 * std::f64::consts::PI * k as f64 / *order as f64;
                let (s, co) = phi.sin_cos();
                elements.push(Element {
                    m: [[co, -s], [s, co]],
                });
                names.push(format!("the rotation by 2π·{k}/{order}"));
            }
            Ok(Group {
                centre: c,
                elements,
                names,
            })
        }
        Symmetry::Mirror { centre, direction } => {
            let c = pick_centre(centre)?;
            let d = direction.unwrap_or([1.0, 0.0]);
            let len = d[0].hypot(d[1]);
            if !(len > 0.0 && len.is_finite()) {
                return Err(ReduceError::InvalidDirection { x: d[0], y: d[1] });
            }
            let l = [d[0] / len, d[1] / len];
            let f = Element {
                m: [
                    [2.0 * l[0] * l[0] - 1.0, 2.0 * l[0] * l[1]],
                    [2.0 * l[1] * l[0], 2.0 * l[1] * l[1] - 1.0],
                ],
            };
            Ok(Group {
                centre: c,
                elements: vec![identity, f],
                names: vec!["the identity".into(), "the reflection".into()],
            })
        }
    }
}

/// The permutations must form the cyclic group: bijections with `π_k = π_1∘π_{k−1}` and
/// `π_1∘π_{N−1} = id`.
fn check_group(perms: &[Vec<usize>], names: &[String]) -> Result<(), ReduceError> {
    let order = perms.len();
    if order < 2 {
        return Ok(());
    }
    let nj = perms[0].len();
    for (k, perm) in perms.iter().enumerate().skip(1) {
        let mut hit = vec![usize::MAX; nj];
        for (j, &i) in perm.iter().enumerate() {
            if hit[i] != usize::MAX {
                return Err(ReduceError::InconsistentOrbit {
                    joint: j,
                    element: names[k].clone(),
                    reason: format!("joints {} and {j} both map to joint {i}", hit[i]),
                });
            }
            hit[i] = j;
        }
        for j in 0..nj {
            let composed = perms[1][perms[k - 1][j]];
            if composed != perm[j] {
                return Err(ReduceError::InconsistentOrbit {
                    joint: j,
                    element: names[k].clone(),
                    reason: format!(
                        "it maps to joint {}, but repeating {} gives joint {composed}",
                        perm[j], names[1]
                    ),
                });
            }
        }
    }
    for j in 0..nj {
        let back = perms[1][perms[order - 1][j]];
        if back != j {
            return Err(ReduceError::InconsistentOrbit {
                joint: j,
                element: names[1].clone(),
                reason: format!("applying it {order} times gives joint {back}"),
            });
        }
    }
    Ok(())
}

/// Orthonormal basis of the directions fixed by every element of a stabiliser: the range of the
/// projector `P = (1/|H|) Σ M` (the group average). Rank 2: `e_x, e_y`; rank 1: the fixed line,
/// oriented so that its largest component is positive; rank 0: none.
fn fixed_basis(stab: &[&Element]) -> Vec<[f64; 2]> {
    let n = stab.len().max(1) as f64;
    let mut p = [[0.0; 2]; 2];
    for g in stab {
        for (pa, ma) in p.iter_mut().zip(&g.m) {
            for (pc, mc) in pa.iter_mut().zip(ma) {
                *pc += mc / n;
            }
        }
    }
    let trace = p[0][0] + p[1][1];
    if trace > 1.5 {
        vec![[1.0, 0.0], [0.0, 1.0]]
    } else if trace > 0.5 {
        let c = if p[0][0] >= p[1][1] { 0 } else { 1 };
        let col = [p[0][c], p[1][c]];
        let len = col[0].hypot(col[1]);
        vec![[col[0] / len, col[1] / len]]
    } else {
        Vec::new()
    }
}

#[cfg(test)]
mod tests;

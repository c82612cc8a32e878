//! Image copies of the sources (DESIGN §4.4): a scene that is one sector of a Z-fold symmetric flow,
//! one half of a mirror-symmetric flow, or one cell of a finite lattice, modelled once and completed
//! by transformed copies.
//!
//! An image is an isometry T(x) = R x + t with R orthogonal (det R = ±1). Image k of a source p has
//! position T_k(x_p); vortex strength det(R_k) R_k α_p (α = ∫ω dV is a pseudovector: a mirror flips
//! the sense of rotation); scalar strength s_p unchanged; dipole moment R_k m_p (a true vector).
//! Equivalently the field of image k is u_k(x) = R_k u_0(T_k⁻¹ x), ∇u_k = R_k ∇u_0 R_kᵀ. The
//! evaluators place every image in the source tree and keep the targets in the modelled part, so
//! distant images cost a few M2L translations of coarse cells and only images next to the targets
//! reach the near field.
//!
//! Sets of images compose: `Images::rotational(5, ..).combine(&Images::mirror(..))` is the group of
//! the 10 products, the identity first.

use crate::error::FmmError;
use crate::geom::{Mat3, Vec3, unit};
use crate::sources::{MAX_COORDINATE, Sources};

/// An isometry x ↦ R x + t of space, with R orthogonal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transform {
    /// The orthogonal part R (a rotation when det R = 1, a reflection composed with one otherwise).
    pub rotation: Mat3,
    /// The translation t.
    pub translation: Vec3,
}

impl Transform {
    /// The identity.
    #[inline]
    pub fn identity() -> Self {
        Self {
            rotation: Mat3::identity(),
            translation: Vec3::zeros(),
        }
    }

    /// The rotation by `angle` (radians, right-handed) about the line through `origin` along `axis`.
    ///
    /// `axis` need not be normalised and may have any finite length, from the smallest subnormal
    /// to `f64::MAX` (it is scaled by a power of two before it is normalised). A zero axis has no
    /// direction: it gives the identity (the [`Images`] constructors reject it with an error).
    /// A non-finite argument gives a non-finite transform, which the evaluators reject.
    pub fn rotation_about(axis: Vec3, origin: Vec3, angle: f64) -> Self {
        let Some(a) = unit(axis) else {
            return Self::identity();
        };
        let (s, c) = angle.sin_cos();
        // Rodrigues: R = c I + s [a]× + (1 − c) a aᵀ.
        let cross = Mat3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0);
        let rotation = Mat3::identity() * c + cross * s + a * a.transpose() * (1.0 - c);
        Self {
            rotation,
            translation: origin - rotation * origin,
        }
    }

    /// The reflection in the plane through `point` with normal `normal`.
    ///
    /// `normal` may have any finite non-zero length, as the axis of
    /// [`rotation_about`](Self::rotation_about). A zero normal has no plane: it gives the identity
    /// (which is not a reflection: det R = +1; the [`Images`] constructors reject it with an error).
    pub fn reflection(normal: Vec3, point: Vec3) -> Self {
        let Some(n) = unit(normal) else {
            return Self::identity();
        };
        let rotation = Mat3::identity() - n * n.transpose() * 2.0;
        Self {
            rotation,
            translation: point - rotation * point,
        }
    }

    /// The translation by `t`.
    pub fn translation(t: Vec3) -> Self {
        Self {
            rotation: Mat3::identity(),
            translation: t,
        }
    }

    /// det R: +1 for proper motions, −1 for those that include a reflection.
    #[inline]
    pub fn det(&self) -> f64 {
        if self.rotation.determinant() < 0.0 { -1.0 } else { 1.0 }
    }

    /// The image of a point, R x + t.
    #[inline]
    pub fn point(&self, x: Vec3) -> Vec3 {
        self.rotation * x + self.translation
    }

    /// The image of a true vector (a dipole moment, a velocity), R v.
    #[inline]
    pub fn vector(&self, v: Vec3) -> Vec3 {
        self.rotation * v
    }

    /// The image of a pseudovector (a vortex strength, a vorticity), det(R) R α.
    #[inline]
    pub fn pseudovector(&self, a: Vec3) -> Vec3 {
        self.rotation * a * self.det()
    }

    /// The composition `self ∘ other` (apply `other` first).
    pub fn after(&self, other: &Transform) -> Transform {
        Transform {
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation + self.translation,
        }
    }

    fn is_identity(&self) -> bool {
        (self.rotation - Mat3::identity()).amax() == 0.0 && self.translation.amax() == 0.0
    }
}

/// A set of image transforms, the identity (the modelled part itself) always first.
#[derive(Clone, Debug, PartialEq)]
pub struct Images {
    transforms: Vec<Transform>,
}

impl Default for Images {
    fn default() -> Self {
        Self::none()
    }
}

impl Images {
    /// No images: the sources alone.
    pub fn none() -> Self {
        Self {
            transforms: vec![Transform::identity()],
        }
    }

    /// Z-fold rotational periodicity about the line through `origin` along `axis`: the sources and
    /// their Z − 1 copies rotated by 2πk/Z, k = 1..Z−1. `z = 1` is no images; at most
    /// [`MAX_COPIES`].
    pub fn rotational(z: usize, axis: Vec3, origin: Vec3) -> Result<Self, FmmError> {
        if z == 0 {
            return Err(FmmError::InvalidImages(
                "rotational images need Z ≥ 1 copies (Z = 1 is no images)".into(),
            ));
        }
        check_copies(z)?;
        check_direction(axis, "rotation axis")?;
        check_point(origin, "rotation origin")?;
        let transforms = (0..z)
            .map(|k| match k {
                0 => Transform::identity(),
                _ => Transform::rotation_about(axis, origin, std::f64::consts::TAU * k as f64 / z as f64),
            })
            .collect();
        let out = Self { transforms };
        out.validate()?;
        Ok(out)
    }

    /// Mirror symmetry in the plane through `point` with normal `normal`: the sources and their
    /// reflection.
    pub fn mirror(normal: Vec3, point: Vec3) -> Result<Self, FmmError> {
        check_direction(normal, "mirror normal")?;
        check_point(point, "mirror point")?;
        let out = Self {
            transforms: vec![Transform::identity(), Transform::reflection(normal, point)],
        };
        out.validate()?;
        Ok(out)
    }

    /// A finite lattice of translations Σ_i n_i a_i with |n_i| ≤ `counts[i]`, for up to three
    /// lattice vectors `vectors[i]`: (2c₁+1)(2c₂+1)(2c₃+1) copies, the untranslated one first, at
    /// most [`MAX_COPIES`] ([`FmmError::TooManyImages`] otherwise).
    pub fn lattice(vectors: &[Vec3], counts: &[usize]) -> Result<Self, FmmError> {
        if vectors.len() != counts.len() || vectors.len() > 3 {
            return Err(FmmError::InvalidImages(format!(
                "a lattice needs one count per lattice vector and at most three vectors \
                 (got {} vectors, {} counts)",
                vectors.len(),
                counts.len()
            )));
        }
        let copies = counts
            .iter()
            .fold(1usize, |n, &c| n.saturating_mul(c.saturating_mul(2).saturating_add(1)));
        check_copies(copies)?;
        let mut out = Self::none();
        for (a, &c) in vectors.iter().zip(counts) {
            check_direction(*a, "lattice vector")?;
            check_point(*a * c as f64, "largest lattice offset")?;
            // c ≤ MAX_COPIES / 2 (checked above), so the conversion is exact.
            let c = c as i64;
            let row = Self {
                transforms: std::iter::once(0)
                    .chain((-c..=c).filter(|&n| n != 0))
                    .map(|n| match n {
                        0 => Transform::identity(),
                        _ => Transform::translation(a * n as f64),
                    })
                    .collect(),
            };
            out = out.combine(&row);
        }
        Ok(out)
    }

    /// Every product `a ∘ b` of a transform of `self` and one of `other` (e.g. a Z-fold rotation
    /// with a mirror), the identity first.
    ///
    /// A product whose translation overflows (two offsets near `f64::MAX`) is kept here and
    /// reported by [`validate`](Self::validate), which every evaluator calls;
    /// [`try_combine`](Self::try_combine) reports it at once.
    ///
    /// # Panics
    /// If the product has more than [`MAX_COPIES`] copies (use [`try_combine`](Self::try_combine)
    /// to get an error instead).
    pub fn combine(&self, other: &Images) -> Images {
        let copies = self.len().saturating_mul(other.len());
        assert!(
            copies <= MAX_COPIES,
            "Images::combine: {copies} copies exceed MAX_COPIES = {MAX_COPIES}"
        );
        let transforms = self
            .transforms
            .iter()
            .flat_map(|a| other.transforms.iter().map(move |b| a.after(b)))
            .collect();
        Images { transforms }
    }

    /// [`combine`](Self::combine), or an error when the product would have more than
    /// [`MAX_COPIES`] copies or one of its transforms is not finite.
    pub fn try_combine(&self, other: &Images) -> Result<Images, FmmError> {
        check_copies(self.len().saturating_mul(other.len()))?;
        let out = self.combine(other);
        out.validate()?;
        Ok(out)
    }

    /// Checks that there are at most [`MAX_COPIES`] copies and that every transform is finite
    /// (the constructors' arguments are checked, but a product of two finite transforms can
    /// overflow, and the fields of a [`Transform`] are public). The evaluators call it first.
    pub fn validate(&self) -> Result<(), FmmError> {
        check_copies(self.len())?;
        let finite = |t: &Transform| t.rotation.iter().chain(t.translation.iter()).all(|v| v.is_finite());
        match self.transforms.iter().position(|t| !finite(t)) {
            Some(copy) => Err(FmmError::InvalidImages(format!(
                "the transform of image copy {copy} is not finite (rotation {:?}, translation {:?}); \
                 keep the image offsets well inside the f64 range",
                self.transforms[copy].rotation.as_slice(),
                self.transforms[copy].translation.as_slice()
            ))),
            None => Ok(()),
        }
    }

    /// The transforms, the identity first.
    pub fn transforms(&self) -> &[Transform] {
        &self.transforms
    }

    /// Number of copies including the modelled part.
    pub fn len(&self) -> usize {
        self.transforms.len()
    }

    /// Always false: the identity is always present.
    pub fn is_empty(&self) -> bool {
        self.transforms.is_empty()
    }

    /// Whether there are no copies besides the modelled part.
    pub fn is_trivial(&self) -> bool {
        self.transforms.iter().all(Transform::is_identity)
    }

    /// Writes every image of `sources` (the identity first) into `out`, reusing its allocations.
    pub fn replicate_into(&self, sources: &Sources<'_>, out: &mut ImageSources) {
        let n_total = sources.len() * self.len();
        out.positions.clear();
        out.positions.reserve(n_total);
        for t in &self.transforms {
            out.positions.extend(sources.positions.iter().map(|&x| t.point(x)));
        }
        fill(
            &mut out.vortex,
            sources.vortex,
            n_total,
            |t, a| t.pseudovector(a),
            &self.transforms,
        );
        fill(
            &mut out.dipole,
            sources.dipole,
            n_total,
            |t, m| t.vector(m),
            &self.transforms,
        );
        self.repeat(&mut out.source, sources.source);
        self.repeat(&mut out.core_size, sources.core_size);
    }

    /// A per-particle scalar that the transforms leave unchanged, once per copy.
    fn repeat(&self, out: &mut Option<Vec<f64>>, input: Option<&[f64]>) {
        match input {
            Some(s) => {
                let v = out.get_or_insert_with(Vec::new);
                v.clear();
                for _ in &self.transforms {
                    v.extend_from_slice(s);
                }
            }
            None => *out = None,
        }
    }
}

/// Checks the replicated `positions` ([`Images::replicate_into`] of `n_base` sources): every
/// coordinate within ±[`MAX_COORDINATE`], else an error naming the caller's index, the copy and the
/// first offending coordinate
/// otherwise (an index into the replicated array would lie past the caller's).
pub(crate) fn check_replicated(n_base: usize, positions: &[Vec3]) -> Result<(), FmmError> {
    match positions
        .iter()
        .position(|p| !p.iter().all(|c| c.abs() <= MAX_COORDINATE))
    {
        Some(j) => Err(FmmError::ImageOutOfRange {
            index: j % n_base,
            copy: j / n_base,
            value: positions[j]
                .iter()
                .copied()
                .find(|c| !(c.abs() <= MAX_COORDINATE))
                .unwrap_or(f64::NAN),
            bound: MAX_COORDINATE,
        }),
        None => Ok(()),
    }
}

fn fill(
    out: &mut Option<Vec<Vec3>>,
    input: Option<&[Vec3]>,
    n_total: usize,
    map: impl Fn(&Transform, Vec3) -> Vec3,
    transforms: &[Transform],
) {
    match input {
        Some(values) => {
            let v = out.get_or_insert_with(Vec::new);
            v.clear();
            v.reserve(n_total);
            for t in transforms {
                v.extend(values.iter().map(|&a| map(t, a)));
            }
        }
        None => *out = None,
    }
}

/// Most copies (the modelled part included) of an image set: every copy is a full set of sources
/// in the source tree, so a million of them is already far beyond any useful scene.
pub const MAX_COPIES: usize = 1_000_000;

fn check_copies(copies: usize) -> Result<(), FmmError> {
    if copies > MAX_COPIES {
        return Err(FmmError::TooManyImages {
            copies,
            max: MAX_COPIES,
        });
    }
    Ok(())
}

fn check_direction(v: Vec3, what: &str) -> Result<(), FmmError> {
    check_point(v, what)?;
    if unit(v).is_none() {
        return Err(FmmError::InvalidImages(format!("the {what} is the zero vector")));
    }
    Ok(())
}

fn check_point(v: Vec3, what: &str) -> Result<(), FmmError> {
    if !(v.x.is_finite() && v.y.is_finite() && v.z.is_finite()) {
        return Err(FmmError::InvalidImages(format!("the {what} {v:?} is not finite")));
    }
    Ok(())
}

/// Owned arrays holding the sources and all their images (see [`Images::replicate_into`]).
#[derive(Clone, Debug, Default)]
pub struct ImageSources {
    /// Positions, copy by copy.
    pub positions: Vec<Vec3>,
    /// Vortex strengths with the pseudovector rule.
    pub vortex: Option<Vec<Vec3>>,
    /// Scalar source strengths (unchanged by the transforms).
    pub source: Option<Vec<f64>>,
    /// Dipole moments (rotated as vectors).
    pub dipole: Option<Vec<Vec3>>,
    /// Per-particle core sizes (unchanged by the transforms).
    pub core_size: Option<Vec<f64>>,
}

impl ImageSources {
    /// A borrowed [`Sources`] view.
    pub fn as_sources(&self) -> Sources<'_> {
        Sources {
            positions: &self.positions,
            vortex: self.vortex.as_deref(),
            source: self.source.as_deref(),
            dipole: self.dipole.as_deref(),
            core_size: self.core_size.as_deref(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Transforms are built from a few trigonometric evaluations and products, so orthogonality and
    /// the group relations hold to a few ulp; 1e-14 leaves room for that and nothing more.
    const TOL: f64 = 1e-14;

    #[test]
    fn rotations_are_proper_and_close_after_z_steps() {
        let axis = Vec3::new(1.0, 2.0, -0.5);
        let origin = Vec3::new(0.3, -0.2, 0.1);
        let im = Images::rotational(5, axis, origin).expect("valid");
        assert_eq!(im.len(), 5);
        let r1 = im.transforms()[1];
        assert!((r1.rotation.determinant() - 1.0).abs() < TOL);
        assert!((r1.rotation.transpose() * r1.rotation - Mat3::identity()).amax() < TOL);
        let mut t = Transform::identity();
        for _ in 0..5 {
            t = r1.after(&t);
        }
        let x = Vec3::new(0.7, 0.1, 2.0);
        assert!((t.point(x) - x).amax() < 10.0 * TOL);
        // Points on the axis are fixed.
        assert!((r1.point(origin + axis * 0.8) - (origin + axis * 0.8)).amax() < TOL);
    }

    #[test]
    fn mirror_flips_pseudovectors_not_vectors() {
        let m = Images::mirror(Vec3::z(), Vec3::new(0.0, 0.0, 1.0)).expect("valid");
        let r = m.transforms()[1];
        assert!(r.det() < 0.0);
        assert!((r.point(Vec3::new(1.0, 2.0, 3.0)) - Vec3::new(1.0, 2.0, -1.0)).amax() < TOL);
        // A vortex along z mirrored in z = const keeps its direction in the rule det·R·α: R flips
        // α_z and det flips it back; the in-plane components flip.
        assert!((r.pseudovector(Vec3::new(1.0, 2.0, 3.0)) - Vec3::new(-1.0, -2.0, 3.0)).amax() < TOL);
        assert!((r.vector(Vec3::new(1.0, 2.0, 3.0)) - Vec3::new(1.0, 2.0, -3.0)).amax() < TOL);
    }

    #[test]
    fn combinations_and_lattices_count_copies() {
        let rot = Images::rotational(3, Vec3::x(), Vec3::zeros()).expect("valid");
        let mir = Images::mirror(Vec3::z(), Vec3::zeros()).expect("valid");
        assert_eq!(rot.combine(&mir).len(), 6);
        let lat = Images::lattice(&[Vec3::x(), Vec3::y()], &[1, 2]).expect("valid");
        assert_eq!(lat.len(), 15);
        assert!(lat.transforms()[0].is_identity());
        assert!(
            Images::rotational(1, Vec3::z(), Vec3::zeros())
                .expect("valid")
                .is_trivial()
        );
        assert!(!rot.is_trivial());
    }

    #[test]
    fn bad_images_are_rejected() {
        assert!(matches!(
            Images::rotational(0, Vec3::z(), Vec3::zeros()),
            Err(FmmError::InvalidImages(_))
        ));
        assert!(Images::rotational(3, Vec3::zeros(), Vec3::zeros()).is_err());
        assert!(Images::mirror(Vec3::new(f64::NAN, 0.0, 1.0), Vec3::zeros()).is_err());
        assert!(Images::lattice(&[Vec3::x()], &[1, 1]).is_err());
        assert!(Images::lattice(&[Vec3::x() * 1e308], &[10]).is_err());
    }

    /// Audit item 2: `normalize` squares the axis, so |axis| = 1e200 overflowed (a 3-fold rotation
    /// became R = −I/2, a mirror R = I) and |axis| ≈ 1e-160 lost digits to underflow (≤ 1e-162 was
    /// called the zero vector). Every finite non-zero length now gives the unit axis's transform,
    /// to the TOL of the group relations (the scaling is exact, so in fact bitwise).
    #[test]
    fn axes_of_any_finite_length_give_the_same_transform() {
        let origin = Vec3::new(0.3, -0.2, 0.1);
        let axis = Vec3::new(0.0, 0.0, 1.0);
        let rot = Images::rotational(3, axis, origin).expect("valid");
        let mir = Images::mirror(axis, origin).expect("valid");
        for scale in [1e200, 1e-160, 1e-200, 1e-320, f64::MAX, 5e-324] {
            let r = Images::rotational(3, axis * scale, origin).expect("a non-zero axis");
            let m = Images::mirror(axis * scale, origin).expect("a non-zero normal");
            for (a, b) in r
                .transforms()
                .iter()
                .zip(rot.transforms())
                .chain(m.transforms().iter().zip(mir.transforms()))
            {
                assert!((a.rotation - b.rotation).amax() < TOL, "scale {scale:e}: {a:?}");
                assert!((a.translation - b.translation).amax() < TOL, "scale {scale:e}: {a:?}");
            }
        }
        let odd = Vec3::new(1.0, 2.0, -0.5);
        let t = Transform::rotation_about(odd * 1e250, origin, 0.7);
        let u = Transform::rotation_about(odd * 1e-250, origin, 0.7);
        assert!((t.rotation - u.rotation).amax() < TOL);
        assert!((t.rotation.transpose() * t.rotation - Mat3::identity()).amax() < TOL);
        // Ordinary axes: exactly the plain normalisation (power-of-two scaling is exact).
        for v in [odd, Vec3::new(3.0, -4.0, 12.0), Vec3::new(1e-3, 7.0, 0.0)] {
            let n = unit(v).expect("non-zero");
            assert_eq!(n.map(f64::to_bits), v.normalize().map(f64::to_bits));
        }
    }

    /// A zero axis or normal has no direction: the public transforms give the identity instead of
    /// NaN, and the constructors report it.
    #[test]
    fn zero_axes_give_the_identity_and_are_rejected_by_the_constructors() {
        let p = Vec3::new(1.0, 2.0, 3.0);
        assert!(Transform::rotation_about(Vec3::zeros(), p, 1.0).is_identity());
        assert!(Transform::reflection(Vec3::zeros(), p).is_identity());
        for e in [
            Images::rotational(3, Vec3::zeros(), p).expect_err("zero axis"),
            Images::mirror(Vec3::zeros(), p).expect_err("zero normal"),
        ] {
            assert!(e.to_string().contains("zero vector"), "{e}");
        }
        assert!(Images::mirror(Vec3::new(0.0, 1e-300, 0.0), p).is_ok());
    }

    #[test]
    fn replication_applies_the_rules() {
        let x = [Vec3::new(1.0, 0.0, 0.5)];
        let a = [Vec3::new(0.0, 1.0, 0.0)];
        let s = [2.0];
        let m = [Vec3::new(1.0, 0.0, 0.0)];
        let src = Sources::new(&x).with_vortex(&a).with_source(&s).with_dipole(&m);
        let im = Images::rotational(4, Vec3::z(), Vec3::zeros())
            .expect("valid")
            .combine(&Images::mirror(Vec3::z(), Vec3::zeros()).expect("valid"));
        let mut out = ImageSources::default();
        im.replicate_into(&src, &mut out);
        assert_eq!(out.positions.len(), 8);
        // Copy 3 = quarter turn after the mirror: (1, 0, 0.5) → (1, 0, −0.5) → (0, 1, −0.5).
        assert!((out.positions[3] - Vec3::new(0.0, 1.0, -0.5)).amax() < TOL);
        let v = out.vortex.as_ref().expect("vortex");
        // α = ŷ: mirror in z gives det·R·α = −ŷ; then the quarter turn maps −ŷ to +x̂.
        assert!((v[3] - Vec3::new(1.0, 0.0, 0.0)).amax() < TOL);
        assert!((out.source.as_ref().expect("source")[7] - 2.0).abs() < TOL);
        assert_eq!(out.as_sources().len(), 8);
    }
}

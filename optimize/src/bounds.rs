//! Box bounds, and the smooth transform that maps an unbounded coordinate into them.
//!
//! [`BoundTransform`] is pycma's default boundary handling (`cma.boundary_handler.BoundTransform`,
//! built on `cma.transformations.BoxConstraintsLinQuadTransformation`): per coordinate, a periodic,
//! continuously differentiable map from the real line onto `[lower, upper]` that is the identity
//! on most of the interval and quadratic in a margin next to each bound. CMA-ES samples and adapts
//! in the unbounded space (the genotype) and hands out the transformed points (the phenotype), so
//! every candidate lies in the box, the distribution is never truncated, and a mean next to a bound
//! is not dragged along by repairs.

use crate::Error;

/// Lower and upper bound per coordinate, both finite, `lower < upper`.
#[derive(Debug, Clone, PartialEq)]
pub struct Bounds {
    lower: Vec<f64>,
    upper: Vec<f64>,
}

impl Bounds {
    /// Checks that both vectors have the same non-zero length and that every coordinate has finite
    /// bounds with `lower < upper`.
    pub fn new(lower: Vec<f64>, upper: Vec<f64>) -> Result<Self, Error> {
        if lower.is_empty() {
            return Err(Error::EmptyDimension);
        }
        if lower.len() != upper.len() {
            return Err(Error::DimensionMismatch {
                what: "upper bounds",
                expected: lower.len(),
                got: upper.len(),
            });
        }
        for (index, (&l, &u)) in lower.iter().zip(&upper).enumerate() {
            if !(l.is_finite() && u.is_finite() && l < u) {
                return Err(Error::InvalidBounds {
                    index,
                    lower: l,
                    upper: u,
                });
            }
        }
        Ok(Self { lower, upper })
    }

    /// The number of coordinates.
    pub fn dimension(&self) -> usize {
        self.lower.len()
    }

    /// The lower bounds.
    pub fn lower(&self) -> &[f64] {
        &self.lower
    }

    /// The upper bounds.
    pub fn upper(&self) -> &[f64] {
        &self.upper
    }

    /// Whether `x` lies in the closed box.
    pub fn contains(&self, x: &[f64]) -> bool {
        x.len() == self.dimension()
            && x.iter()
                .zip(self.lower.iter().zip(&self.upper))
                .all(|(&v, (&l, &u))| l <= v && v <= u)
    }

    /// `x` clipped into the box, coordinate by coordinate.
    pub fn clip(&self, x: &[f64]) -> Vec<f64> {
        x.iter()
            .zip(self.lower.iter().zip(&self.upper))
            .map(|(&v, (&l, &u))| v.clamp(l, u))
            .collect()
    }

    /// Checks that `x` has the bounds' dimension and lies in the box.
    pub(crate) fn check_point(&self, x: &[f64]) -> Result<(), Error> {
        if x.len() != self.dimension() {
            return Err(Error::DimensionMismatch {
                what: "bounds",
                expected: x.len(),
                got: self.dimension(),
            });
        }
        for (index, (&v, (&l, &u))) in x.iter().zip(self.lower.iter().zip(&self.upper)).enumerate()
        {
            if !(l <= v && v <= u) {
                return Err(Error::OutsideBounds {
                    index,
                    value: v,
                    lower: l,
                    upper: u,
                });
            }
        }
        Ok(())
    }
}

/// pycma's `BoxConstraintsLinQuadTransformation` for finite bounds: the identity on
/// `[lower + a_l, upper - a_u]`, a quadratic from `lower - a_l` to `lower + a_l` (and its mirror
/// image at the upper bound), continued periodically with period `2 (upper - lower + a_l + a_u)`.
/// The margins are `a_l = min((upper - lower) / 2, max(1, |lower|) / 20)` and likewise `a_u`, as in
/// pycma's default `margin_width2`.
#[derive(Debug, Clone, PartialEq)]
pub struct BoundTransform {
    bounds: Bounds,
    a_l: Vec<f64>,
    a_u: Vec<f64>,
}

impl BoundTransform {
    /// The transform into `bounds`.
    pub fn new(bounds: Bounds) -> Self {
        let margin = |b: f64, width: f64| (width / 2.0).min(b.abs().max(1.0) / 20.0);
        let (a_l, a_u) = bounds
            .lower
            .iter()
            .zip(&bounds.upper)
            .map(|(&l, &u)| (margin(l, u - l), margin(u, u - l)))
            .unzip();
        Self { bounds, a_l, a_u }
    }

    /// The bounds mapped into.
    pub fn bounds(&self) -> &Bounds {
        &self.bounds
    }

    /// Maps a genotype (any point) to its phenotype in the box.
    pub fn transform(&self, x: &[f64]) -> Vec<f64> {
        (0..x.len()).map(|i| self.transform_i(x[i], i)).collect()
    }

    /// The genotype in `[lower - a_l, upper + a_u]` whose transform is `y`; `y` must lie in the
    /// box.
    pub fn inverse(&self, y: &[f64]) -> Vec<f64> {
        (0..y.len()).map(|i| self.inverse_i(y[i], i)).collect()
    }

    /// Shifts `x` by whole periods into `[lower - a_l, upper + a_u]` and mirrors it there; the
    /// transform of the result equals the transform of `x`.
    fn shift_or_mirror_i(&self, mut x: f64, i: usize) -> f64 {
        let (lb, ub, al, au) = self.coordinate(i);
        if x < lb - 2.0 * al - (ub - lb) / 2.0 || x > ub + 2.0 * au + (ub - lb) / 2.0 {
            let r = 2.0 * (ub - lb + al + au); // the period
            let s = lb - 2.0 * al - (ub - lb) / 2.0; // the start of a period
            x -= r * ((x - s) / r).floor();
        }
        if x > ub + au {
            x -= 2.0 * (x - ub - au);
        }
        if x < lb - al {
            x += 2.0 * (lb - al - x);
        }
        x
    }

    fn transform_i(&self, x: f64, i: usize) -> f64 {
        let x = self.shift_or_mirror_i(x, i);
        let (lb, ub, al, au) = self.coordinate(i);
        let y = if x < lb + al {
            lb + (x - (lb - al)).powi(2) / (4.0 * al)
        } else if x < ub - au {
            x
        } else {
            ub - (x - (ub + au)).powi(2) / (4.0 * au)
        };
        // Each branch lies in the box up to rounding; the clamp guards the last bit.
        y.clamp(lb, ub)
    }

    fn inverse_i(&self, y: f64, i: usize) -> f64 {
        let (lb, ub, al, au) = self.coordinate(i);
        if y < lb + al {
            (lb - al) + 2.0 * (al * (y - lb)).sqrt()
        } else if y < ub - au {
            y
        } else {
            (ub + au) - 2.0 * (au * (ub - y)).sqrt()
        }
    }

    fn coordinate(&self, i: usize) -> (f64, f64, f64, f64) {
        (
            self.bounds.lower[i],
            self.bounds.upper[i],
            self.a_l[i],
            self.a_u[i],
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn transform() -> BoundTransform {
        BoundTransform::new(Bounds::new(vec![0.0, -3.0], vec![1.0, 100.0]).unwrap())
    }

    #[test]
    fn identity_inside_the_margins() {
        let t = transform();
        // Margins: coordinate 0 has a_l = a_u = 0.05; coordinate 1 has a_l = 0.15, a_u = 5.
        assert_eq!(t.transform(&[0.5, 0.0]), vec![0.5, 0.0]);
        assert_eq!(t.transform(&[0.06, 94.9]), vec![0.06, 94.9]);
        assert_ne!(t.transform(&[0.04, 95.1]), vec![0.04, 95.1]);
    }

    #[test]
    fn every_point_maps_into_the_box() {
        let t = transform();
        let mut x = -1e6;
        while x < 1e6 {
            let y = t.transform(&[x, x]);
            assert!(t.bounds().contains(&y), "{x} -> {y:?}");
            x += 977.3;
        }
        for x in [-1e300, -1e17, -2.5, -0.05, 0.0, 1.05, 1e17, 1e300] {
            assert!(t.bounds().contains(&t.transform(&[x, x])));
        }
    }

    #[test]
    fn inverse_undoes_transform() {
        let t = transform();
        for k in 0..=200 {
            let y = [f64::from(k) / 200.0, -3.0 + 103.0 * f64::from(k) / 200.0];
            let back = t.transform(&t.inverse(&y));
            for (a, b) in back.iter().zip(&y) {
                assert!(
                    (a - b).abs() <= 1e-12 * (1.0 + b.abs()),
                    "{back:?} vs {y:?}"
                );
            }
        }
    }

    #[test]
    fn continuous_across_the_margins_and_periods() {
        let t = transform();
        // A fine walk over several periods of coordinate 0 (period 2.2) never jumps.
        let h = 1e-4;
        let mut x = -5.0;
        let mut previous = t.transform(&[x, 0.0])[0];
        while x < 5.0 {
            x += h;
            let y = t.transform(&[x, 0.0])[0];
            assert!((y - previous).abs() <= h * (1.0 + 1e-9), "jump at {x}");
            previous = y;
        }
    }

    #[test]
    fn bad_bounds_are_refused() {
        assert_eq!(
            Bounds::new(vec![0.0, 1.0], vec![1.0, 1.0]),
            Err(Error::InvalidBounds {
                index: 1,
                lower: 1.0,
                upper: 1.0
            })
        );
        assert!(matches!(
            Bounds::new(vec![0.0], vec![f64::INFINITY]),
            Err(Error::InvalidBounds { index: 0, .. })
        ));
        assert!(matches!(
            Bounds::new(vec![0.0], vec![1.0, 2.0]),
            Err(Error::DimensionMismatch { .. })
        ));
        assert_eq!(Bounds::new(vec![], vec![]), Err(Error::EmptyDimension));
    }
}

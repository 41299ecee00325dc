//! A second-order dual number over two blocks of variables — the state's `NX` and the input's
//! `NU` — for the exact Hessians of the AD path in one pass of `f`.
//!
//! [`num_dual`]'s `Dual2Vec` needs a single dimension, which stable Rust cannot write as
//! `NX + NU`; with it the wrapper made three passes (`xx`, `uu`, and a hyper-dual for `xu`),
//! each carrying a dense square Hessian through every operation. This type keeps the value, both
//! gradients, and the Hessian as its three blocks, computing only the upper triangles of the
//! symmetric `xx` and `uu` blocks. Two bit masks record which variables a value can depend on,
//! and every loop skips the rows and columns outside them (a model's terms are sparse: `ωx·qx`
//! has one Hessian entry); an order tag skips the Hessian of constants and linear terms. On the
//! quadrotor one pass takes 0.29 of the three (the study "Automatic derivatives in one pass"
//! in `git show 0c2046f:BENCHMARKS.md`).
//!
//! It implements [`DualNum`], so a model written for any [`AdScalar`](super::AdScalar) runs on
//! it unchanged; its functions follow `num_dual`'s second-order chain rule, which the tests
//! use as the oracle.

use num_dual::{DualNum, DualStruct, Mappable};
use num_traits::{FromPrimitive, Inv, Num, One, Signed, Zero};
use std::fmt;
use std::iter::{Product, Sum};
use std::ops::{
    Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Rem, RemAssign, Sub, SubAssign,
};

/// What is known to be zero: lets products with constants and linear terms skip the Hessian.
/// Invariant: the parts a lower order says are zero are stored as zeros (and so are the entries
/// outside the dependency masks).
const CONSTANT: u8 = 0;
const LINEAR: u8 = 1;
const GENERAL: u8 = 2;

/// Value, gradient and Hessian with respect to `(x, u)`, `x` of `NX` and `u` of `NU` entries.
/// The `xx` and `uu` blocks hold their upper triangles (`j >= i`); [`HessianDual::hessian`]
/// returns them whole.
#[derive(Clone, Copy, Debug)]
pub struct HessianDual<const NX: usize, const NU: usize> {
    re: f64,
    order: u8,
    /// The indices of `x` and of `u` the value may depend on: outside them every gradient
    /// entry, and every Hessian row and column, is zero, so products of the sparse terms models
    /// are made of skip them.
    mx: u64,
    mu: u64,
    gx: [f64; NX],
    gu: [f64; NU],
    hxx: [[f64; NX]; NX],
    hxu: [[f64; NU]; NX],
    huu: [[f64; NU]; NU],
}

impl<const NX: usize, const NU: usize> HessianDual<NX, NU> {
    /// A constant.
    pub fn constant(re: f64) -> Self {
        Self {
            re,
            order: CONSTANT,
            mx: 0,
            mu: 0,
            gx: [0.0; NX],
            gu: [0.0; NU],
            hxx: [[0.0; NX]; NX],
            hxu: [[0.0; NU]; NX],
            huu: [[0.0; NU]; NU],
        }
    }

    /// The state variable `x[i]` at value `re` (`i < NX`, like an index).
    pub fn state(re: f64, i: usize) -> Self {
        let mut d = Self::constant(re);
        d.gx[i] = 1.0;
        d.order = LINEAR;
        d.mx = bit(i);
        d
    }

    /// The input variable `u[j]` at value `re` (`j < NU`, like an index).
    pub fn input(re: f64, j: usize) -> Self {
        let mut d = Self::constant(re);
        d.gu[j] = 1.0;
        d.order = LINEAR;
        d.mu = bit(j);
        d
    }

    /// The value.
    pub fn value(&self) -> f64 {
        self.re
    }

    /// The gradient `(∂/∂x, ∂/∂u)`.
    pub fn gradient(&self) -> ([f64; NX], [f64; NU]) {
        (self.gx, self.gu)
    }

    /// The Hessian's blocks `(xx, xu, uu)`, row-major, the symmetric ones mirrored whole.
    #[allow(clippy::type_complexity)]
    pub fn hessian(&self) -> ([[f64; NX]; NX], [[f64; NU]; NX], [[f64; NU]; NU]) {
        let (mut xx, mut uu) = (self.hxx, self.huu);
        mirror(&mut xx);
        mirror(&mut uu);
        (xx, self.hxu, uu)
    }

    /// `self += s · o` (value and derivatives) without a temporary: `Σ yᵢ fᵢ` in place.
    pub fn add_scaled(&mut self, s: f64, o: &Self) {
        self.re += s * o.re;
        self.add_parts(s, o);
    }

    /// Multiplies every derivative part by `s` (not the value).
    #[inline]
    fn scale_parts(&mut self, s: f64) {
        if self.order == CONSTANT {
            return;
        }
        let (mx, mu) = (self.mx, self.mu);
        each(mx, NX, |i| self.gx[i] *= s);
        each(mu, NU, |j| self.gu[j] *= s);
        if self.order == GENERAL {
            each(mx, NX, |i| {
                each_from(mx, i, NX, |j| self.hxx[i][j] *= s);
                each(mu, NU, |j| self.hxu[i][j] *= s);
            });
            each(mu, NU, |i| each_from(mu, i, NU, |j| self.huu[i][j] *= s));
        }
    }

    /// Adds `s` times `o`'s derivative parts to this one's.
    #[inline]
    fn add_parts(&mut self, s: f64, o: &Self) {
        if o.order == CONSTANT {
            return;
        }
        let (mx, mu) = (o.mx, o.mu);
        each(mx, NX, |i| self.gx[i] += s * o.gx[i]);
        each(mu, NU, |j| self.gu[j] += s * o.gu[j]);
        if o.order == GENERAL {
            each(mx, NX, |i| {
                each_from(mx, i, NX, |j| self.hxx[i][j] += s * o.hxx[i][j]);
                each(mu, NU, |j| self.hxu[i][j] += s * o.hxu[i][j]);
            });
            each(mu, NU, |i| {
                each_from(mu, i, NU, |j| self.huu[i][j] += s * o.huu[i][j]);
            });
        }
        self.order = self.order.max(o.order);
        self.mx |= mx;
        self.mu |= mu;
    }

    /// `self ← self · o` for two non-constant numbers, in one pass over the Hessian:
    /// `∇²(ab) = b∇²a + a∇²b + ∇a∇bᵀ + ∇b∇aᵀ`.
    #[inline]
    fn mul_in_place(&mut self, o: &Self) {
        let (a, b) = (self.re, o.re);
        let (ga, gb) = ((self.gx, self.gu), (&o.gx, &o.gu));
        let (mx, mu) = (self.mx | o.mx, self.mu | o.mu);
        each(mx, NX, |i| {
            each_from(mx, i, NX, |j| {
                let h = b * self.hxx[i][j] + a * o.hxx[i][j];
                self.hxx[i][j] = h + ga.0[i] * gb.0[j] + gb.0[i] * ga.0[j];
            });
            each(mu, NU, |j| {
                let h = b * self.hxu[i][j] + a * o.hxu[i][j];
                self.hxu[i][j] = h + ga.0[i] * gb.1[j] + gb.0[i] * ga.1[j];
            });
        });
        each(mu, NU, |i| {
            each_from(mu, i, NU, |j| {
                let h = b * self.huu[i][j] + a * o.huu[i][j];
                self.huu[i][j] = h + ga.1[i] * gb.1[j] + gb.1[i] * ga.1[j];
            });
        });
        each(mx, NX, |i| self.gx[i] = b * self.gx[i] + a * gb.0[i]);
        each(mu, NU, |j| self.gu[j] = b * self.gu[j] + a * gb.1[j]);
        self.re = a * b;
        self.order = GENERAL;
        (self.mx, self.mu) = (mx, mu);
    }

    /// `g(self)` from `g`'s value and first two derivatives at `self`'s value:
    /// `∇g = g′∇a`, `∇²g = g′∇²a + g″∇a∇aᵀ`.
    #[inline]
    fn chain_rule(&self, f0: f64, f1: f64, f2: f64) -> Self {
        let mut r = *self;
        r.re = f0;
        if self.order == CONSTANT {
            return r;
        }
        let (gx, gu, mx, mu) = (&self.gx, &self.gu, self.mx, self.mu);
        each(mx, NX, |i| {
            each_from(mx, i, NX, |j| {
                r.hxx[i][j] = f1 * r.hxx[i][j] + f2 * gx[i] * gx[j];
            });
            each(mu, NU, |j| {
                r.hxu[i][j] = f1 * r.hxu[i][j] + f2 * gx[i] * gu[j]
            });
        });
        each(mu, NU, |i| {
            each_from(mu, i, NU, |j| {
                r.huu[i][j] = f1 * r.huu[i][j] + f2 * gu[i] * gu[j];
            });
        });
        each(mx, NX, |i| r.gx[i] *= f1);
        each(mu, NU, |j| r.gu[j] *= f1);
        r.order = GENERAL;
        r
    }
}

/// `f(i)` for every index `i < n` in `mask` — every index when `n > 64`, which masks do not
/// reach (such blocks are treated as dense).
#[inline(always)]
fn each(mask: u64, n: usize, mut f: impl FnMut(usize)) {
    if n > 64 {
        (0..n).for_each(f);
        return;
    }
    let mut m = mask;
    while m != 0 {
        f(m.trailing_zeros() as usize);
        m &= m - 1;
    }
}

/// [`each`] over the indices `>= i` (an upper triangle's row).
#[inline(always)]
fn each_from(mask: u64, i: usize, n: usize, f: impl FnMut(usize)) {
    if n > 64 {
        (i..n).for_each(f);
    } else {
        each(mask & (u64::MAX << i), n, f);
    }
}

/// The mask bit of index `i` (none beyond 64: those blocks are dense).
fn bit(i: usize) -> u64 {
    if i < 64 {
        1 << i
    } else {
        0
    }
}

/// Copies the upper triangle onto the lower one.
fn mirror<const N: usize>(m: &mut [[f64; N]; N]) {
    for i in 0..N {
        for j in 0..i {
            m[i][j] = m[j][i];
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Arithmetic
// ---------------------------------------------------------------------------------------------

impl<const NX: usize, const NU: usize> Add for HessianDual<NX, NU> {
    type Output = Self;
    #[inline]
    fn add(mut self, o: Self) -> Self {
        self.re += o.re;
        self.add_parts(1.0, &o);
        self
    }
}

impl<const NX: usize, const NU: usize> Sub for HessianDual<NX, NU> {
    type Output = Self;
    #[inline]
    fn sub(mut self, o: Self) -> Self {
        self.re -= o.re;
        self.add_parts(-1.0, &o);
        self
    }
}

impl<const NX: usize, const NU: usize> Mul for HessianDual<NX, NU> {
    type Output = Self;
    #[inline]
    fn mul(mut self, o: Self) -> Self {
        if self.order == CONSTANT {
            return o * self.re;
        }
        if o.order == CONSTANT {
            return self * o.re;
        }
        self.mul_in_place(&o);
        self
    }
}

impl<const NX: usize, const NU: usize> Div for HessianDual<NX, NU> {
    type Output = Self;
    #[inline]
    fn div(self, o: Self) -> Self {
        if o.order == CONSTANT {
            return self / o.re;
        }
        self * o.recip()
    }
}

impl<const NX: usize, const NU: usize> Rem for HessianDual<NX, NU> {
    type Output = Self;
    /// `a − b·trunc(a/b)`, differentiated where `trunc` is constant.
    fn rem(self, o: Self) -> Self {
        let q = (self.re / o.re).trunc();
        let mut r = self - o * q;
        r.re = self.re % o.re;
        r
    }
}

impl<const NX: usize, const NU: usize> Neg for HessianDual<NX, NU> {
    type Output = Self;
    #[inline]
    fn neg(self) -> Self {
        self * -1.0
    }
}

impl<const NX: usize, const NU: usize> Mul<f64> for HessianDual<NX, NU> {
    type Output = Self;
    #[inline]
    fn mul(mut self, s: f64) -> Self {
        self.re *= s;
        self.scale_parts(s);
        self
    }
}

impl<const NX: usize, const NU: usize> Div<f64> for HessianDual<NX, NU> {
    type Output = Self;
    #[inline]
    fn div(mut self, s: f64) -> Self {
        self.re /= s;
        self.scale_parts(1.0 / s);
        self
    }
}

impl<const NX: usize, const NU: usize> Add<f64> for HessianDual<NX, NU> {
    type Output = Self;
    #[inline]
    fn add(mut self, s: f64) -> Self {
        self.re += s;
        self
    }
}

impl<const NX: usize, const NU: usize> Sub<f64> for HessianDual<NX, NU> {
    type Output = Self;
    #[inline]
    fn sub(mut self, s: f64) -> Self {
        self.re -= s;
        self
    }
}

impl<const NX: usize, const NU: usize> Rem<f64> for HessianDual<NX, NU> {
    type Output = Self;
    fn rem(mut self, s: f64) -> Self {
        self.re %= s;
        self
    }
}

/// The by-reference and assigning forms, through the by-value ones (the type is `Copy`).
macro_rules! forward_ops {
    ($($op:ident $method:ident $assign:ident $assign_method:ident),*) => {$(
        impl<const NX: usize, const NU: usize> $op<&HessianDual<NX, NU>> for HessianDual<NX, NU> {
            type Output = Self;
            #[inline]
            fn $method(self, o: &Self) -> Self {
                $op::$method(self, *o)
            }
        }
        impl<const NX: usize, const NU: usize> $assign<f64> for HessianDual<NX, NU> {
            #[inline]
            fn $assign_method(&mut self, o: f64) {
                *self = $op::$method(*self, o);
            }
        }
    )*};
}
forward_ops!(
    Add add AddAssign add_assign,
    Sub sub SubAssign sub_assign,
    Mul mul MulAssign mul_assign,
    Div div DivAssign div_assign,
    Rem rem RemAssign rem_assign
);

/// `+=` and `-=` in place (the accumulations models write); the others through their operator.
impl<const NX: usize, const NU: usize> AddAssign for HessianDual<NX, NU> {
    #[inline]
    fn add_assign(&mut self, o: Self) {
        self.re += o.re;
        self.add_parts(1.0, &o);
    }
}

impl<const NX: usize, const NU: usize> SubAssign for HessianDual<NX, NU> {
    #[inline]
    fn sub_assign(&mut self, o: Self) {
        self.re -= o.re;
        self.add_parts(-1.0, &o);
    }
}

impl<const NX: usize, const NU: usize> MulAssign for HessianDual<NX, NU> {
    #[inline]
    fn mul_assign(&mut self, o: Self) {
        *self = *self * o;
    }
}

impl<const NX: usize, const NU: usize> DivAssign for HessianDual<NX, NU> {
    #[inline]
    fn div_assign(&mut self, o: Self) {
        *self = *self / o;
    }
}

impl<const NX: usize, const NU: usize> RemAssign for HessianDual<NX, NU> {
    fn rem_assign(&mut self, o: Self) {
        *self = *self % o;
    }
}

impl<const NX: usize, const NU: usize> Inv for HessianDual<NX, NU> {
    type Output = Self;
    fn inv(self) -> Self {
        self.recip()
    }
}

impl<const NX: usize, const NU: usize> Zero for HessianDual<NX, NU> {
    fn zero() -> Self {
        Self::constant(0.0)
    }
    fn is_zero(&self) -> bool {
        self.re == 0.0
    }
}

impl<const NX: usize, const NU: usize> One for HessianDual<NX, NU> {
    fn one() -> Self {
        Self::constant(1.0)
    }
}

impl<const NX: usize, const NU: usize> Num for HessianDual<NX, NU> {
    type FromStrRadixErr = <f64 as Num>::FromStrRadixErr;
    fn from_str_radix(s: &str, radix: u32) -> Result<Self, <f64 as Num>::FromStrRadixErr> {
        f64::from_str_radix(s, radix).map(Self::constant)
    }
}

impl<const NX: usize, const NU: usize> Signed for HessianDual<NX, NU> {
    fn abs(&self) -> Self {
        if self.re >= 0.0 {
            *self
        } else {
            -*self
        }
    }
    fn abs_sub(&self, other: &Self) -> Self {
        if self.re > other.re {
            *self - *other
        } else {
            Self::zero()
        }
    }
    fn signum(&self) -> Self {
        Self::constant(if self.re == 0.0 {
            0.0
        } else {
            self.re.signum()
        })
    }
    fn is_positive(&self) -> bool {
        self.re.is_sign_positive()
    }
    fn is_negative(&self) -> bool {
        self.re.is_sign_negative()
    }
}

impl<const NX: usize, const NU: usize> Sum for HessianDual<NX, NU> {
    fn sum<I: Iterator<Item = Self>>(iter: I) -> Self {
        iter.fold(Self::zero(), |a, b| a + b)
    }
}

impl<const NX: usize, const NU: usize> Product for HessianDual<NX, NU> {
    fn product<I: Iterator<Item = Self>>(iter: I) -> Self {
        iter.fold(Self::one(), |a, b| a * b)
    }
}

impl<const NX: usize, const NU: usize> From<f64> for HessianDual<NX, NU> {
    fn from(v: f64) -> Self {
        Self::constant(v)
    }
}

impl<const NX: usize, const NU: usize> FromPrimitive for HessianDual<NX, NU> {
    fn from_i64(n: i64) -> Option<Self> {
        f64::from_i64(n).map(Self::constant)
    }
    fn from_u64(n: u64) -> Option<Self> {
        f64::from_u64(n).map(Self::constant)
    }
    fn from_f64(n: f64) -> Option<Self> {
        Some(Self::constant(n))
    }
}

/// Comparisons look at the value only, so code takes the branches it takes on `f64`.
impl<const NX: usize, const NU: usize> PartialEq for HessianDual<NX, NU> {
    fn eq(&self, o: &Self) -> bool {
        self.re == o.re
    }
}

impl<const NX: usize, const NU: usize> PartialEq<f64> for HessianDual<NX, NU> {
    fn eq(&self, o: &f64) -> bool {
        self.re == *o
    }
}

impl<const NX: usize, const NU: usize> PartialOrd for HessianDual<NX, NU> {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        self.re.partial_cmp(&o.re)
    }
}

impl<const NX: usize, const NU: usize> PartialOrd<f64> for HessianDual<NX, NU> {
    fn partial_cmp(&self, o: &f64) -> Option<std::cmp::Ordering> {
        self.re.partial_cmp(o)
    }
}

impl<const NX: usize, const NU: usize> fmt::Display for HessianDual<NX, NU> {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        write!(f, "{} + {:?}ε + {:?}δ", self.re, self.gx, self.gu)
    }
}

impl<const NX: usize, const NU: usize> DualStruct for HessianDual<NX, NU> {
    type Real = f64;
    type Inner = f64;
    fn re(&self) -> f64 {
        self.re
    }
    fn from_inner(inner: &f64) -> Self {
        Self::constant(*inner)
    }
}

impl<const NX: usize, const NU: usize> Mappable<Self> for HessianDual<NX, NU> {
    type Output<O> = O;
    fn map_dual<G: Fn(Self) -> O, O>(self, g: G) -> O {
        g(self)
    }
}

// ---------------------------------------------------------------------------------------------
// Functions: each `chain_rule(g(a), g'(a), g''(a))`, as in `num_dual`
// ---------------------------------------------------------------------------------------------

impl<const NX: usize, const NU: usize> DualNum for HessianDual<NX, NU> {
    type Primitive = f64;
    const NDERIV: usize = 2;
    type InnerDual = f64;

    fn from_re(re: f64) -> Self {
        Self::constant(re)
    }

    fn scale(self, factor: &f64) -> Self {
        self * *factor
    }

    fn recip(&self) -> Self {
        let r = self.re.recip();
        self.chain_rule(r, -r * r, 2.0 * r * r * r)
    }

    fn powi(&self, n: i32) -> Self {
        match n {
            0 => Self::one(),
            1 => *self,
            2 => *self * *self,
            _ => {
                // Saturating: `i32::MIN - 2` would overflow (x^MIN is 0 or ∞ anyway).
                let p = self.re.powi(n.saturating_sub(2));
                let f = f64::from(n);
                self.chain_rule(p * self.re * self.re, f * p * self.re, f * (f - 1.0) * p)
            }
        }
    }

    fn powf(&self, n: f64) -> Self {
        if n == 0.0 {
            return Self::one();
        }
        if n == 1.0 {
            return *self;
        }
        let p = self.re.powf(n - 2.0);
        self.chain_rule(p * self.re * self.re, n * p * self.re, n * (n - 1.0) * p)
    }

    fn sqrt(&self) -> Self {
        let s = self.re.sqrt();
        let f1 = 0.5 / s;
        self.chain_rule(s, f1, -0.5 * f1 / self.re)
    }

    fn cbrt(&self) -> Self {
        let c = self.re.cbrt();
        let f1 = c / (3.0 * self.re);
        self.chain_rule(c, f1, -2.0 * f1 / (3.0 * self.re))
    }

    fn exp(&self) -> Self {
        let e = self.re.exp();
        self.chain_rule(e, e, e)
    }

    fn exp2(&self) -> Self {
        let (e, l) = (self.re.exp2(), std::f64::consts::LN_2);
        self.chain_rule(e, e * l, e * l * l)
    }

    fn exp_m1(&self) -> Self {
        let e = self.re.exp();
        self.chain_rule(self.re.exp_m1(), e, e)
    }

    fn ln(&self) -> Self {
        let r = self.re.recip();
        self.chain_rule(self.re.ln(), r, -r * r)
    }

    fn log(&self, base: f64) -> Self {
        let r = self.re.recip() / base.ln();
        self.chain_rule(self.re.log(base), r, -r / self.re)
    }

    fn log2(&self) -> Self {
        self.log(2.0).with_value(self.re.log2())
    }

    fn log10(&self) -> Self {
        self.log(10.0).with_value(self.re.log10())
    }

    fn ln_1p(&self) -> Self {
        let r = (1.0 + self.re).recip();
        self.chain_rule(self.re.ln_1p(), r, -r * r)
    }

    fn sin(&self) -> Self {
        let (s, c) = self.re.sin_cos();
        self.chain_rule(s, c, -s)
    }

    fn cos(&self) -> Self {
        let (s, c) = self.re.sin_cos();
        self.chain_rule(c, -s, -c)
    }

    fn tan(&self) -> Self {
        let t = self.re.tan();
        let f1 = 1.0 + t * t;
        self.chain_rule(t, f1, 2.0 * t * f1)
    }

    fn sin_cos(&self) -> (Self, Self) {
        (self.sin(), self.cos())
    }

    fn asin(&self) -> Self {
        let r = (1.0 - self.re * self.re).recip();
        let f1 = r.sqrt();
        self.chain_rule(self.re.asin(), f1, self.re * f1 * r)
    }

    fn acos(&self) -> Self {
        let r = (1.0 - self.re * self.re).recip();
        let f1 = -r.sqrt();
        self.chain_rule(self.re.acos(), f1, self.re * f1 * r)
    }

    fn atan(&self) -> Self {
        let r = (1.0 + self.re * self.re).recip();
        self.chain_rule(self.re.atan(), r, -2.0 * self.re * r * r)
    }

    fn atan2(&self, other: Self) -> Self {
        (*self / other).atan().with_value(self.re.atan2(other.re))
    }

    fn sinh(&self) -> Self {
        let (s, c) = (self.re.sinh(), self.re.cosh());
        self.chain_rule(s, c, s)
    }

    fn cosh(&self) -> Self {
        let (s, c) = (self.re.sinh(), self.re.cosh());
        self.chain_rule(c, s, c)
    }

    fn tanh(&self) -> Self {
        let t = self.re.tanh();
        let f1 = 1.0 - t * t;
        self.chain_rule(t, f1, -2.0 * t * f1)
    }

    fn asinh(&self) -> Self {
        let r = (1.0 + self.re * self.re).recip();
        let f1 = r.sqrt();
        self.chain_rule(self.re.asinh(), f1, -self.re * f1 * r)
    }

    fn acosh(&self) -> Self {
        let r = (self.re * self.re - 1.0).recip();
        let f1 = r.sqrt();
        self.chain_rule(self.re.acosh(), f1, -self.re * f1 * r)
    }

    fn atanh(&self) -> Self {
        let r = (1.0 - self.re * self.re).recip();
        self.chain_rule(self.re.atanh(), r, 2.0 * self.re * r * r)
    }

    fn sph_j0(&self) -> Self {
        if self.re.abs() < f64::EPSILON {
            Self::one() - *self * *self / 6.0
        } else {
            self.sin() / *self
        }
    }

    fn sph_j1(&self) -> Self {
        if self.re.abs() < f64::EPSILON {
            *self / 3.0
        } else {
            let (s, c) = self.sin_cos();
            (s - *self * c) / (*self * *self)
        }
    }

    fn sph_j2(&self) -> Self {
        if self.re.abs() < f64::EPSILON {
            *self * *self / 15.0
        } else {
            let (s, c) = self.sin_cos();
            let s2 = *self * *self;
            ((s - *self * c) * 3.0 - s2 * s) / (s2 * *self)
        }
    }
}

impl<const NX: usize, const NU: usize> HessianDual<NX, NU> {
    /// The same derivatives with the value `re` (for functions computed through another).
    fn with_value(mut self, re: f64) -> Self {
        self.re = re;
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Const, U1};
    use num_dual::{Derivative, Dual2Vec};

    type H = HessianDual<2, 1>;
    type D = Dual2Vec<f64, Const<3>>;

    /// The same function on both types: the oracle is `num_dual`'s `Dual2Vec` over all three
    /// variables.
    fn both(g: impl Fn(&dyn Fn(usize) -> Var) -> Var, v: [f64; 3]) {
        let h = g(&|i| {
            Var::H(if i < 2 {
                H::state(v[i], i)
            } else {
                H::input(v[i], 0)
            })
        });
        let d = g(&|i| {
            Var::D(D::new(
                v[i],
                Derivative::derivative_generic(U1, Const::<3>, i),
                Derivative::none(),
            ))
        });
        let (Var::H(h), Var::D(d)) = (h, d) else {
            unreachable!()
        };
        let (gx, gu) = h.gradient();
        let (xx, xu, uu) = h.hessian();
        let grad = [gx[0], gx[1], gu[0]];
        let hess = [
            [xx[0][0], xx[0][1], xu[0][0]],
            [xx[1][0], xx[1][1], xu[1][0]],
            [xu[0][0], xu[1][0], uu[0][0]],
        ];
        let dg = d.v1.unwrap_generic(U1, Const::<3>);
        let dh = d.v2.unwrap_generic(Const::<3>, Const::<3>);
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * (1.0 + b.abs());
        assert!(close(h.value(), d.re), "value {} vs {}", h.value(), d.re);
        for i in 0..3 {
            assert!(close(grad[i], dg[i]), "gradient {i}: {grad:?} vs {dg}");
            for j in 0..3 {
                assert!(close(hess[i][j], dh[(i, j)]), "hessian: {hess:?} vs {dh}");
            }
        }
    }

    #[derive(Clone, Copy)]
    enum Var {
        H(H),
        D(D),
    }

    /// Applies the same [`DualNum`] expression to either type.
    macro_rules! on_both {
        ($v:expr, |$a:ident, $b:ident, $c:ident| $e:expr) => {{
            fn f<T: DualNum<Primitive = f64> + Copy>($a: T, $b: T, $c: T) -> T {
                $e
            }
            both(
                |s| match (s(0), s(1), s(2)) {
                    (Var::H(a), Var::H(b), Var::H(c)) => Var::H(f(a, b, c)),
                    (Var::D(a), Var::D(b), Var::D(c)) => Var::D(f(a, b, c)),
                    _ => unreachable!(),
                },
                $v,
            )
        }};
    }

    #[test]
    fn every_function_matches_num_dual() {
        for v in [[0.3, 0.7, 0.45], [-0.2, 0.55, 0.9], [0.6, -0.35, 0.1]] {
            on_both!(v, |a, b, c| a * b + c * a - b / c + a * 2.0 - 1.5);
            on_both!(v, |a, b, c| (a * b * c).recip() + (a - b) * (b - c) * 3.0);
            on_both!(v, |a, b, c| a.powi(3) * b.powi(-2)
                + c.powi(2)
                + a.powi(0)
                + b.powi(1));
            on_both!(v, |a, b, c| (a * a + 1.0).powf(1.7)
                + (b * b + c).powf(2.0)
                + c.powf(1.0));
            on_both!(v, |a, b, c| (a * a + b * b + 0.1).sqrt() * c
                + (b * b + 0.2).cbrt());
            on_both!(v, |a, b, c| (a * b).exp() + c.exp2() * a + (b * c).exp_m1());
            on_both!(v, |a, b, c| {
                let p = a * a + b * b + 0.5;
                p.ln() * c + p.log(3.0) + p.log2() * a + p.log10() + (b * c).ln_1p()
            });
            on_both!(v, |a, b, c| (a * c).sin() * b.cos() + (a + b).tan() * c);
            on_both!(v, |a, b, c| {
                let (s, k) = (a * b).sin_cos();
                s * c + k * a
            });
            on_both!(v, |a, b, c| (a * 0.5).asin() * b
                + (b * c).acos()
                + (a * c).atan());
            on_both!(v, |a, b, c| a.atan2(b) * c + b.atan2(c + 2.0));
            on_both!(v, |a, b, c| (a * b).sinh()
                + (b * c).cosh() * a
                + (a + c).tanh());
            on_both!(v, |a, b, c| (a * b).asinh()
                + (b * b + 1.5).acosh() * c
                + (a * c).atanh());
            on_both!(v, |a, b, c| (a * b).sph_j0()
                + (b + c).sph_j1() * a
                + (a + 2.0).sph_j2());
            on_both!(v, |a, b, c| (a * b).abs() + (a - c).abs() * b
                - (c * 3.0).signum() * a);
            on_both!(v, |a, b, c| {
                let mut s = a;
                s += b * c;
                s -= a * 0.5;
                s *= c;
                s /= b + 3.0;
                s * 2.0 / 4.0 + 1.0 - (-c)
            });
            on_both!(v, |a, b, c| [a, b, c].into_iter().sum::<T>()
                * [a + 1.0, b, c].into_iter().product::<T>());
        }
    }

    /// Past 64 variables the masks do not reach and the blocks are dense: same derivatives.
    #[test]
    fn wide_blocks_are_dense_and_exact() {
        type W = HessianDual<66, 65>;
        let (x0, x65, u64_) = (W::state(0.5, 0), W::state(-2.0, 65), W::input(3.0, 64));
        let f = x0 * x65 + x65 * x65 * u64_ + (x0 * u64_).sin();
        let (gx, gu) = f.gradient();
        let (xx, xu, uu) = f.hessian();
        let c = (0.5f64 * 3.0).cos();
        let s = (0.5f64 * 3.0).sin();
        assert!((gx[0] - (-2.0 + 3.0 * c)).abs() < 1e-14 && (gx[65] - (0.5 - 12.0)).abs() < 1e-14);
        assert!((gu[64] - (4.0 + 0.5 * c)).abs() < 1e-14);
        assert!((xx[0][65] - 1.0).abs() < 1e-14 && (xx[65][0] - 1.0).abs() < 1e-14);
        assert!((xx[65][65] - 6.0).abs() < 1e-14 && (xx[0][0] + 9.0 * s).abs() < 1e-14);
        assert!((xu[65][64] + 4.0).abs() < 1e-14);
        assert!((xu[0][64] - (c - 1.5 * s)).abs() < 1e-14);
        assert!((uu[64][64] + 0.25 * s).abs() < 1e-14);
        let nonzero = xx
            .iter()
            .flatten()
            .chain(xu.iter().flatten())
            .filter(|v| **v != 0.0);
        assert_eq!(nonzero.count(), 6);
    }

    #[test]
    fn constants_and_linear_terms_carry_no_hessian() {
        let x = H::state(2.0, 0);
        let k = H::constant(3.0);
        let lin = x * k + k - x * 0.5;
        assert_eq!(lin.order, LINEAR);
        assert_eq!(lin.hessian().0, [[0.0; 2]; 2]);
        assert_eq!((k * k).order, CONSTANT);
        // An extreme exponent gives a number, not an overflow.
        assert_eq!(H::state(2.0, 0).powi(i32::MIN).value(), 0.0);
        assert_eq!((x * x).hessian().0, [[2.0, 0.0], [0.0, 0.0]]);
        // The remainder: a − b·trunc(a/b), its value f64's.
        let r = H::state(7.5, 0) % H::input(2.0, 0);
        assert_eq!(r.value(), 1.5);
        assert_eq!(r.gradient(), ([1.0, 0.0], [-3.0]));
    }
}

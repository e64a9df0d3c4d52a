//! The memory of extrema (return-point memory, wiping-out) and the active pair it selects.

use super::*;

/// The active branch: which table, which two curves, and the extremum it started from
/// (`None` on a major curve, whose output is the curve itself).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Active {
    /// Heating (FOA) or cooling (FOD).
    pub branch: Branch,
    /// The two curves and their weights.
    pub pair: Pair,
    /// `(T_mem, y_mem)` of (2.20), or `None` on a major curve.
    pub anchor: Option<Extremum>,
}

/// The hysteresis memory: a fixed-capacity stack of alternating extrema over a virtual bottom.
/// Equality compares the live part only.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
#[serde(try_from = "MemoryRepr", into = "MemoryRepr")]
pub struct Memory {
    base: Branch,
    pub(super) len: usize,
    pub(super) stack: [Extremum; MEMORY_CAPACITY],
    pub(super) peak: Extremum,
    overflows: u64,
}

/// Serialised form of [`Memory`]: only the live part of the stack.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct MemoryRepr {
    base: Branch,
    pub(super) stack: Vec<Extremum>,
    pub(super) peak: Extremum,
    overflows: u64,
}

impl From<Memory> for MemoryRepr {
    fn from(m: Memory) -> Self {
        Self {
            base: m.base,
            stack: m.extrema().to_vec(),
            peak: m.peak,
            overflows: m.overflows,
        }
    }
}

impl TryFrom<MemoryRepr> for Memory {
    type Error = String;
    fn try_from(r: MemoryRepr) -> Result<Self, String> {
        if r.stack.len() > MEMORY_CAPACITY {
            return Err(format!(
                "memory holds {} extrema, capacity is {MEMORY_CAPACITY}",
                r.stack.len()
            ));
        }
        let all = r.stack.iter().chain(std::iter::once(&r.peak));
        if all.clone().any(|e| !(e.t.is_finite() && e.y.is_finite())) {
            return Err("memory extrema must be finite".into());
        }
        let mut m = Memory::new(r.base, r.peak);
        m.stack[..r.stack.len()].copy_from_slice(&r.stack);
        m.len = r.stack.len();
        m.overflows = r.overflows;
        Ok(m)
    }
}

impl PartialEq for Memory {
    fn eq(&self, o: &Self) -> bool {
        self.base == o.base
            && self.extrema() == o.extrema()
            && self.peak == o.peak
            && self.overflows == o.overflows
    }
}

impl Memory {
    pub(super) fn new(base: Branch, peak: Extremum) -> Self {
        Self {
            base,
            len: 0,
            stack: [peak; MEMORY_CAPACITY],
            peak,
            overflows: 0,
        }
    }

    /// The branch the model is on now: the bottom's, flipped once per stored extremum.
    #[inline]
    pub fn branch(&self) -> Branch {
        if self.len.is_multiple_of(2) {
            self.base
        } else {
            self.base.flip()
        }
    }

    /// The stored extrema, oldest first (the virtual bottom excluded).
    #[inline]
    pub fn extrema(&self) -> &[Extremum] {
        &self.stack[..self.len]
    }

    /// The running extremum of the current branch: the point a reversal would store.
    #[inline]
    pub fn peak(&self) -> Extremum {
        self.peak
    }

    /// How often a full stack dropped its innermost loop.
    #[inline]
    pub fn overflows(&self) -> u64 {
        self.overflows
    }

    /// The direction of the virtual bottom (heating: major ascending; cooling: major descending).
    #[inline]
    pub fn base(&self) -> Branch {
        self.base
    }

    pub(super) fn push(&mut self, e: Extremum) {
        if self.len == MEMORY_CAPACITY {
            // Drop the innermost (smallest) loop; parity, hence the branch, is kept.
            self.len -= 2;
            self.overflows += 1;
        }
        self.stack[self.len] = e;
        self.len += 1;
    }
}

//! The state vector's named blocks. Every submodel finds its states here, so adding one
//! (a side reaction) is one entry in this layout and one file that fills its rows.

use std::ops::Range;

/// Where each block of the state sits:
/// `[c_s⁻ (n⁻), L_sei?, c_Li,plated?, c_Li,dead?, c_s⁺ (n⁺), c_e (n_e), T_core, T_surface]`.
/// The side-reaction states sit next to the negative particle whose flux they share, so the
/// Jacobian's side-reaction terms touch two neighbouring blocks and their solves stay short.
/// Concentrations in mol/m³ (plated and dead lithium per m³ of negative electrode), the SEI
/// thickness in m, temperatures in K. The side-reaction states exist only when their reaction
/// is enabled, so a cell without side reactions has the paper's state and cost.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StateLayout {
    /// Solid concentration in the negative and positive particles (centre to surface).
    pub particles: [Range<usize>; 2],
    /// Electrolyte concentration across negative electrode, separator, positive electrode.
    pub electrolyte: Range<usize>,
    /// SEI thickness L_sei in m (with SEI growth).
    pub sei: Option<usize>,
    /// Reversibly plated lithium c_Li at this index and dead lithium at the next (with plating).
    pub plating: Option<usize>,
    pub core: usize,
    pub surface: usize,
    pub n: usize,
}

impl StateLayout {
    pub fn new(particles: [usize; 2], electrolyte: usize, sei: bool, plating: bool) -> Self {
        let mut at = 0;
        let mut take = |k: usize| {
            let r = at..at + k;
            at += k;
            r
        };
        let p0 = take(particles[0]);
        let sei = sei.then(|| take(1).start);
        let plating = plating.then(|| take(2).start);
        let p1 = take(particles[1]);
        let e = take(electrolyte);
        let core = take(1).start;
        let surface = take(1).start;
        StateLayout {
            particles: [p0, p1],
            electrolyte: e,
            sei,
            plating,
            core,
            surface,
            n: at,
        }
    }

    /// The side-reaction states (empty without side reactions).
    pub fn side(&self) -> Range<usize> {
        self.particles[0].end..self.particles[1].start
    }

    /// Start indices of the blocks the Jacobian's band does not couple, plus n. The
    /// side-reaction states share the negative particle's block: the band couples them with
    /// its surface row.
    pub fn band_blocks(&self) -> Vec<usize> {
        vec![
            self.particles[0].start,
            self.particles[1].start,
            self.electrolyte.start,
            self.core,
            self.n,
        ]
    }

    /// What state `i` is, with its unit (for messages about a state vector).
    pub fn describe(&self, i: usize) -> &'static str {
        match i {
            _ if self.particles[0].contains(&i) => "negative particle concentration, mol/m³",
            _ if self.particles[1].contains(&i) => "positive particle concentration, mol/m³",
            _ if self.electrolyte.contains(&i) => "electrolyte concentration, mol/m³",
            _ if Some(i) == self.sei => "SEI thickness, m",
            _ if Some(i) == self.plating => "plated lithium concentration, mol/m³",
            _ if self.plating.map(|p| p + 1) == Some(i) => "dead lithium concentration, mol/m³",
            _ if i == self.core => "core temperature, K",
            _ if i == self.surface => "surface temperature, K",
            _ => "beyond the state",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_tile_the_state_with_and_without_side_reactions() {
        let plain = StateLayout::new([5, 6], 7, false, false);
        assert_eq!(plain.n, 20);
        assert_eq!((plain.core, plain.surface), (18, 19));
        assert!(plain.side().is_empty());
        assert_eq!(plain.band_blocks(), vec![0, 5, 11, 18, 20]);
        let all = StateLayout::new([5, 6], 7, true, true);
        assert_eq!(all.n, 23);
        assert_eq!((all.sei, all.plating), (Some(5), Some(6)));
        assert_eq!(all.side(), 5..8);
        assert_eq!(all.particles[1], 8..14);
        assert_eq!(all.band_blocks(), vec![0, 8, 14, 21, 23]);
        assert_eq!(all.describe(7), "dead lithium concentration, mol/m³");
        assert_eq!(all.describe(8), "positive particle concentration, mol/m³");
        let plating = StateLayout::new([5, 6], 7, false, true);
        assert_eq!(
            (plating.sei, plating.plating, plating.core),
            (None, Some(5), 20)
        );
    }
}

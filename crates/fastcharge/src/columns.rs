//! The one table of a run's output columns: name (with its unit), unit, meaning and accessor.
//!
//! The CSV header and rows, the Python dicts and numpy columns, the Python type stub and the
//! finiteness check of every result all read this table, so a column added here appears in all
//! of them with one spelling (a test compares the stub with the table).

use crate::run::Record;

/// Which records a column belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Group {
    /// Time and the applied inputs (every run).
    Input,
    /// The model's outputs (every run, and each `Cell.step`).
    Output,
    /// The controller's diagnostics (closed-loop runs).
    Controller,
    /// What the sensors read and the estimator believed (closed-loop runs).
    Estimator,
}

impl Group {
    /// Columns only a closed loop has.
    pub fn closed_loop_only(self) -> bool {
        matches!(self, Group::Controller | Group::Estimator)
    }
}

impl Group {
    /// The group's name as the Python table and the stub write it.
    pub fn name(self) -> &'static str {
        match self {
            Group::Input => "input",
            Group::Output => "output",
            Group::Controller => "controller",
            Group::Estimator => "estimator",
        }
    }
}

/// One output column.
#[derive(Clone, Copy, Debug)]
pub struct Column {
    /// Name with its unit, as in the CSV header and the Python attribute.
    pub name: &'static str,
    /// Unit (SI; `1` for a fraction or a count or flag).
    pub unit: &'static str,
    /// What it is.
    pub doc: &'static str,
    pub group: Group,
    /// Decimals written to CSV (`None`: the shortest exact form).
    pub decimals: Option<usize>,
    /// The value in a record.
    pub get: fn(&Record) -> f64,
}

impl Column {
    /// The value of `r` formatted for CSV.
    pub fn format(&self, r: &Record) -> String {
        let v = (self.get)(r);
        match self.decimals {
            Some(d) => format!("{v:.d$}"),
            None => format!("{v}"),
        }
    }
}

fn flag(b: bool) -> f64 {
    b as u8 as f64
}

/// Every column, in CSV order.
pub const COLUMNS: &[Column] = &[
    Column {
        name: "time_s",
        unit: "s",
        doc: "time since the start of the run",
        group: Group::Input,
        decimals: None,
        get: |r| r.time_s,
    },
    Column {
        name: "current_a",
        unit: "A",
        doc: "current applied over the interval that ends here (> 0 charges)",
        group: Group::Input,
        decimals: Some(6),
        get: |r| r.current_a,
    },
    Column {
        name: "voltage_v",
        unit: "V",
        doc: "terminal voltage",
        group: Group::Output,
        decimals: Some(6),
        get: |r| r.outputs.voltage_v,
    },
    Column {
        name: "anode_potential_v",
        unit: "V",
        doc: "anode potential vs Li/Li+ (paper eq. 1); below 0 V lithium plates",
        group: Group::Output,
        decimals: Some(6),
        get: |r| r.outputs.anode_potential_v,
    },
    Column {
        name: "core_temperature_k",
        unit: "K",
        doc: "core temperature",
        group: Group::Output,
        decimals: Some(4),
        get: |r| r.outputs.core_temperature_k,
    },
    Column {
        name: "surface_temperature_k",
        unit: "K",
        doc: "surface temperature",
        group: Group::Output,
        decimals: Some(4),
        get: |r| r.outputs.surface_temperature_k,
    },
    Column {
        name: "soc",
        unit: "1",
        doc: "state of charge (fraction)",
        group: Group::Output,
        decimals: Some(6),
        get: |r| r.outputs.soc,
    },
    Column {
        name: "r_out_k_per_w",
        unit: "K/W",
        doc: "outer thermal resistance applied over the interval",
        group: Group::Input,
        decimals: Some(4),
        get: |r| r.r_out_k_per_w,
    },
    Column {
        name: "heat_w",
        unit: "W",
        doc: "heat generation (paper eq. 4, plus reversible heat)",
        group: Group::Output,
        decimals: Some(6),
        get: |r| r.outputs.heat_w,
    },
    Column {
        name: "ocv_v",
        unit: "V",
        doc: "open-circuit voltage at the core temperature",
        group: Group::Output,
        decimals: Some(6),
        get: |r| r.outputs.ocv_v,
    },
    Column {
        name: "anode_potential_separator_v",
        unit: "V",
        doc: "anode potential vs Li/Li+ at the negative electrode's separator interface, where it is lowest (the SPMe's potential profile)",
        group: Group::Output,
        decimals: Some(6),
        get: |r| r.outputs.anode_potential_separator_v,
    },
    Column {
        name: "capacity_loss_sei_ah",
        unit: "Ah",
        doc: "lithium lost to SEI growth since the run's start (0 without SEI)",
        group: Group::Output,
        decimals: None,
        get: |r| r.capacity_loss_sei_ah(),
    },
    Column {
        name: "capacity_loss_plating_ah",
        unit: "Ah",
        doc: "lithium lost to plating (plated + dead) since the run's start (0 without plating; negative where lithium plated before the run strips back)",
        group: Group::Output,
        decimals: None,
        get: |r| r.capacity_loss_plating_ah(),
    },
    Column {
        name: "plated_lithium_ah",
        unit: "Ah",
        doc: "reversibly plated lithium on the anode now (it may strip back)",
        group: Group::Output,
        decimals: None,
        get: |r| r.outputs.plated_lithium_ah,
    },
    Column {
        name: "controller_ms",
        unit: "ms",
        doc: "wall time of the controller call that chose this interval's inputs",
        group: Group::Controller,
        decimals: Some(4),
        get: |r| r.controller_ms,
    },
    Column {
        name: "qp_solves",
        unit: "1",
        doc: "QPs the controller solved for this interval (MPC SQP iterations)",
        group: Group::Controller,
        decimals: Some(0),
        get: |r| r.qp_solves as f64,
    },
    Column {
        name: "softened",
        unit: "1",
        doc: "1 when an output constraint needed its slack",
        group: Group::Controller,
        decimals: Some(0),
        get: |r| flag(r.softened),
    },
    Column {
        name: "fallback",
        unit: "1",
        doc: "1 when the optimiser failed and the safe fallback action was applied",
        group: Group::Controller,
        decimals: Some(0),
        get: |r| flag(r.fallback),
    },
    Column {
        name: "unchecked_warm_start",
        unit: "1",
        doc: "1 when the MPC applied its warm start without an accepted improvement (line search failed at the first iteration)",
        group: Group::Controller,
        decimals: Some(0),
        get: |r| flag(r.unchecked_warm_start),
    },
    Column {
        name: "measured_voltage_v",
        unit: "V",
        doc: "terminal voltage as the voltage sensor read it (noise, bias, quantisation, hold)",
        group: Group::Estimator,
        decimals: Some(6),
        get: |r| r.estimate.measured_voltage_v,
    },
    Column {
        name: "measured_surface_temperature_k",
        unit: "K",
        doc: "surface temperature as its sensor read it",
        group: Group::Estimator,
        decimals: Some(4),
        get: |r| r.estimate.measured_surface_temperature_k,
    },
    Column {
        name: "measured_current_a",
        unit: "A",
        doc: "current over the interval that ends here as the current sensor read it",
        group: Group::Estimator,
        decimals: Some(6),
        get: |r| r.estimate.measured_current_a,
    },
    Column {
        name: "estimated_soc",
        unit: "1",
        doc: "state of charge the estimator believes (fraction; the charge stops on it)",
        group: Group::Estimator,
        decimals: Some(6),
        get: |r| r.estimate.soc,
    },
    Column {
        name: "estimated_anode_potential_v",
        unit: "V",
        doc: "anode potential (x-average) the estimator believes",
        group: Group::Estimator,
        decimals: Some(6),
        get: |r| r.estimate.anode_potential_v,
    },
    Column {
        name: "estimated_anode_potential_std_v",
        unit: "V",
        doc: "one standard deviation of the estimated anode potential (0 for the open-loop estimator)",
        group: Group::Estimator,
        decimals: Some(7),
        get: |r| r.estimate.anode_potential_std_v,
    },
    Column {
        name: "estimated_core_temperature_k",
        unit: "K",
        doc: "core temperature the estimator believes",
        group: Group::Estimator,
        decimals: Some(4),
        get: |r| r.estimate.core_temperature_k,
    },
    Column {
        name: "estimated_core_temperature_std_k",
        unit: "K",
        doc: "one standard deviation of the estimated core temperature (0 for the open-loop estimator)",
        group: Group::Estimator,
        decimals: Some(4),
        get: |r| r.estimate.core_temperature_std_k,
    },
    Column {
        name: "estimator_ms",
        unit: "ms",
        doc: "wall time of the estimator's update at this instant",
        group: Group::Estimator,
        decimals: Some(4),
        get: |r| r.estimate.estimator_ms,
    },
];

/// The columns of a run: inputs and outputs, and the controller's and estimator's with
/// `closed_loop`.
pub fn of_run(closed_loop: bool) -> impl Iterator<Item = &'static Column> {
    COLUMNS
        .iter()
        .filter(move |c| closed_loop || !c.group.closed_loop_only())
}

/// The first column whose value in `r` is not finite.
pub fn first_non_finite(r: &Record) -> Option<&'static Column> {
    COLUMNS.iter().find(|c| !(c.get)(r).is_finite())
}

/// The columns as the comment block of the Python type stub (`_core.pyi`, between its
/// `BEGIN COLUMNS` and `END COLUMNS` lines).
pub fn stub_block() -> String {
    COLUMNS
        .iter()
        .map(|c| {
            format!(
                "#   {} [{}] ({}): {}\n",
                c.name,
                c.unit,
                c.group.name(),
                c.doc
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_carry_units() {
        let mut names: Vec<_> = COLUMNS.iter().map(|c| c.name).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), COLUMNS.len());
        for c in COLUMNS {
            let suffix_ok = match c.unit {
                "1" => true,
                u => c
                    .name
                    .ends_with(&format!("_{}", u.to_lowercase().replace('/', "_per_"))),
            };
            assert!(
                suffix_ok,
                "{} does not end with its unit {}",
                c.name, c.unit
            );
        }
    }

    /// The Python stub lists exactly the table (regenerate the block from the message).
    #[test]
    fn python_stub_lists_the_table() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../fastcharge-py/python/fastcharge/_core.pyi"
        );
        let text = std::fs::read_to_string(path).unwrap();
        let begin = text.find("# BEGIN COLUMNS").unwrap();
        let start = begin + text[begin..].find('\n').unwrap() + 1;
        let end = text.find("# END COLUMNS").unwrap();
        assert_eq!(
            &text[start..end],
            stub_block(),
            "the column block of {path} differs from columns::COLUMNS; replace it with:\n{}",
            stub_block()
        );
    }

    #[test]
    fn a_nan_anywhere_is_found_by_name() {
        let mut r = Record::at(0.0, 0.0, 14.0, Default::default());
        assert!(first_non_finite(&r).is_none());
        r.outputs.ocv_v = f64::NAN;
        assert_eq!(first_non_finite(&r).map(|c| c.name), Some("ocv_v"));
    }
}

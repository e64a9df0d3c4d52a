//! The per-period record: every field logged on `/sma/ID/state` and `/sma/ID/control`, defined
//! once, with its JSON type, unit, whether it can be missing and its meaning (SPEC section 6).
//!
//! The fields the control step computes are the members of
//! [`StepOutput`](crate::controller::StepOutput), declared with [`step_output!`] so that the
//! struct and its [`Field`] table are one listing; the rest (what the loop measured, what it
//! gave the controller, its timing) are [`LOOP_FIELDS`]. The binding converts a step's output
//! from the table, and the Python side derives the MCAP schemas, the run-log columns and the
//! replay's comparison from it (`smactl.logs.record`), so adding a logged field is one line
//! here plus its computation.

/// The JSON type of a logged field.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// A float (JSON number).
    Number,
    /// A whole number (JSON integer).
    Integer,
    /// `true` / `false`.
    Boolean,
    /// Text (a code such as a fault or a mode).
    String,
    /// A list of floats.
    NumberArray,
}

impl Kind {
    /// The JSON Schema type name (`number`, `integer`, `boolean`, `string`, `array`).
    pub fn json_type(self) -> &'static str {
        match self {
            Kind::Number => "number",
            Kind::Integer => "integer",
            Kind::Boolean => "boolean",
            Kind::String => "string",
            Kind::NumberArray => "array",
        }
    }
}

/// The topic a field is logged on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Topic {
    /// `/sma/ID/state`: measurements, estimates, setpoint.
    State,
    /// `/sma/ID/control`: the decision and its diagnostics.
    Control,
    /// Both topics (their shared time stamp `t`).
    Both,
    /// Not a logged field (reported another way, e.g. as an event).
    Unlogged,
}

impl Topic {
    /// `state`, `control`, `both` or `unlogged`.
    pub fn as_str(self) -> &'static str {
        match self {
            Topic::State => "state",
            Topic::Control => "control",
            Topic::Both => "both",
            Topic::Unlogged => "unlogged",
        }
    }
}

/// Who produces a field's value each period.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Source {
    /// The control step ([`StepOutput`](crate::controller::StepOutput)).
    Output,
    /// What the loop gave the control step ([`StepInput`](crate::controller::StepInput)).
    Input,
    /// The DAQ's sample (measured, or the simulated plant's truth).
    Daq,
    /// The control loop itself (time, mode).
    Loop,
    /// Measured around the control step by its caller (the binding): its duration.
    Timing,
}

impl Source {
    /// `output`, `input`, `daq`, `loop` or `timing`.
    pub fn as_str(self) -> &'static str {
        match self {
            Source::Output => "output",
            Source::Input => "input",
            Source::Daq => "daq",
            Source::Loop => "loop",
            Source::Timing => "timing",
        }
    }
}

/// One field of the per-period record.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Field {
    /// The key in the log message (and in the binding's step output).
    pub name: &'static str,
    /// Its JSON type.
    pub kind: Kind,
    /// SI unit (`""`: dimensionless; strain is a fraction, 0.01 = 1 %).
    pub unit: &'static str,
    /// True if the value can be missing (NaN, or not known in some runs): the key is then left
    /// out of the message; false if every message has it.
    pub nullable: bool,
    /// The topic it is logged on.
    pub topic: Topic,
    /// Who produces it.
    pub source: Source,
    /// True if `smactl replay` must reproduce the recorded value bit for bit.
    pub replayed: bool,
    /// One line: what it means (doc-comment text, leading space kept; trim it).
    pub doc: &'static str,
}

/// A step output's value, typed as its [`Kind`] says.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Value {
    /// A float.
    F64(f64),
    /// A whole number.
    Int(i64),
    /// A flag.
    Bool(bool),
    /// A code.
    Str(&'static str),
}

impl Value {
    /// The value as a float (whole numbers and flags converted; codes NaN).
    pub fn as_f64(self) -> f64 {
        match self {
            Value::F64(x) => x,
            Value::Int(i) => i as f64,
            Value::Bool(b) => f64::from(u8::from(b)),
            Value::Str(_) => f64::NAN,
        }
    }
}

impl From<f64> for Value {
    fn from(x: f64) -> Self {
        Value::F64(x)
    }
}

impl From<u32> for Value {
    fn from(x: u32) -> Self {
        Value::Int(i64::from(x))
    }
}

impl From<u8> for Value {
    fn from(x: u8) -> Self {
        Value::Int(i64::from(x))
    }
}

impl From<bool> for Value {
    fn from(x: bool) -> Self {
        Value::Bool(x)
    }
}

/// Declares the step output struct and its [`Field`] table from one listing: per field its doc
/// comment (its lines joined are the meaning), name, Rust type, value before the step computes it, then `Kind, unit, nullable, Topic,
/// replayed`. The fields' order is the order `smactl replay` reports a mismatch in.
macro_rules! step_output {
    (
        $(#[$meta:meta])*
        pub struct $name:ident {
            $(
                $(#[doc = $doc:literal])+
                $field:ident : $ty:ty = $empty:expr =>
                    $kind:ident, $unit:literal, $nullable:literal, $topic:ident, $replayed:literal;
            )*
        }
    ) => {
        $(#[$meta])*
        pub struct $name {
            $( $(#[doc = $doc])+ pub $field: $ty, )*
        }

        impl $name {
            /// How many fields.
            pub const LEN: usize = [$(stringify!($field)),*].len();

            /// The fields, in declaration order (the order of [`Self::values`]).
            pub const FIELDS: [$crate::record::Field; Self::LEN] = [$(
                $crate::record::Field {
                    name: stringify!($field),
                    kind: $crate::record::Kind::$kind,
                    unit: $unit,
                    nullable: $nullable,
                    topic: $crate::record::Topic::$topic,
                    source: $crate::record::Source::Output,
                    replayed: $replayed,
                    doc: concat!($($doc),+),
                },
            )*];

            /// The output before the step computes anything (zero current, no estimate).
            pub(crate) fn empty() -> Self {
                Self { $( $field: $empty, )* }
            }

            /// The field values in [`Self::FIELDS`] order.
            pub fn values(&self) -> [$crate::record::Value; Self::LEN] {
                [$( $crate::record::Value::from(self.$field), )*]
            }
        }
    };
}
pub(crate) use step_output;

/// The record's fields that the control step does not compute, in log order.
pub const LOOP_FIELDS: [Field; 19] = [
    loop_field(
        "t",
        Kind::Number,
        "s",
        false,
        Topic::Both,
        Source::Loop,
        "time since the run began",
    ),
    loop_field(
        "current_a",
        Kind::Number,
        "A",
        true,
        Topic::State,
        Source::Daq,
        "measured wire current",
    ),
    loop_field(
        "voltage_v",
        Kind::Number,
        "V",
        true,
        Topic::State,
        Source::Daq,
        "measured voltage across the wire",
    ),
    loop_field(
        "resistance_ohm",
        Kind::Number,
        "ohm",
        true,
        Topic::State,
        Source::Input,
        "V/I as measured (missing: the model's resistance was used)",
    ),
    loop_field(
        "strain",
        Kind::Number,
        "",
        true,
        Topic::State,
        Source::Input,
        "measured strain, fraction (0.01 = 1 %)",
    ),
    loop_field(
        "latency_s",
        Kind::Number,
        "s",
        true,
        Topic::State,
        Source::Input,
        "how old the strain reading was when used: a camera frame's capture time to this \
         period (missing where not known: every other sensor)",
    ),
    loop_field(
        "setpoint",
        Kind::Number,
        "",
        true,
        Topic::State,
        Source::Input,
        "strain setpoint, fraction (missing in open loop and identification)",
    ),
    loop_field(
        "mode",
        Kind::String,
        "",
        false,
        Topic::State,
        Source::Loop,
        "mpc | pid | open-loop | idle | safe",
    ),
    loop_field(
        "strain_true",
        Kind::Number,
        "",
        true,
        Topic::State,
        Source::Daq,
        "simulated plant only: true strain, fraction",
    ),
    loop_field(
        "temperature_true_c",
        Kind::Number,
        "C",
        true,
        Topic::State,
        Source::Daq,
        "simulated plant only: true temperature",
    ),
    loop_field(
        "valid",
        Kind::Boolean,
        "",
        true,
        Topic::State,
        Source::Input,
        "the loop passed the sample as valid (missing in identification logs)",
    ),
    loop_field(
        "open_loop_a",
        Kind::Number,
        "A",
        true,
        Topic::State,
        Source::Input,
        "the open-loop current the controller was given",
    ),
    loop_field(
        "setpoint_preview",
        Kind::NumberArray,
        "",
        true,
        Topic::State,
        Source::Input,
        "the next periods' setpoints the MPC was given (a trajectory)",
    ),
    loop_field(
        "current_cap_a",
        Kind::Number,
        "A",
        true,
        Topic::State,
        Source::Input,
        "the cap on the command the controller was given (the output ramp after a cleared \
         fault; missing without one)",
    ),
    loop_field(
        "reset_c",
        Kind::Number,
        "C",
        true,
        Topic::State,
        Source::Input,
        "the controller was restarted from this temperature estimate before this period (a \
         cleared fault; missing otherwise)",
    ),
    loop_field(
        "temperature_measured_c",
        Kind::Number,
        "C",
        true,
        Topic::State,
        Source::Daq,
        "measured wire temperature (null where the DAQ measures none)",
    ),
    loop_field(
        "supply_v",
        Kind::Number,
        "V",
        true,
        Topic::State,
        Source::Daq,
        "pwm: the measured supply voltage the driver switches (null where it is not measured)",
    ),
    loop_field(
        "command_sent",
        Kind::Number,
        "",
        true,
        Topic::Control,
        Source::Loop,
        "what was sent to the driver where it differs from command_a: a pwm duty on a measured \
         supply, command_a (Vs / Vs(k))^2 capped at u_max, so the power is the model's (missing: \
         command_a was sent)",
    ),
    loop_field(
        "solve_us",
        Kind::Number,
        "us",
        false,
        Topic::Control,
        Source::Timing,
        "controller step time",
    ),
];

const fn loop_field(
    name: &'static str,
    kind: Kind,
    unit: &'static str,
    nullable: bool,
    topic: Topic,
    source: Source,
    doc: &'static str,
) -> Field {
    Field {
        name,
        kind,
        unit,
        nullable,
        topic,
        source,
        replayed: false,
        doc,
    }
}

#[cfg(test)]
mod tests;

//! What can be wrong with a line of a text scan, or with its columns.

/// What is wrong with a line of a text scan.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TextError {
    /// A field the scan uses is not a number.
    #[error("field {field} ('{name}') is '{value}', not a number")]
    NotANumber {
        /// The field's 1-based position.
        field: usize,
        /// Its column's name.
        name: String,
        /// What the field holds.
        value: String,
    },
    /// A field the scan uses holds a number beyond f32's range (±3.4e38; `1e309` and beyond
    /// are beyond f64's too, and count the same).
    #[error("field {field} ('{name}') is {value}, beyond the range of a 32-bit float")]
    BeyondF32 {
        /// The field's 1-based position.
        field: usize,
        /// Its column's name.
        name: String,
        /// The number as written.
        value: String,
    },
    /// A reading past the end of the schedule's grid, which does not repeat.
    #[error(
        "the log goes on past the schedule's grid of {grid} samples (repeat = true in the \
         schedule reads each grid as a run)"
    )]
    PastSchedule {
        /// Samples in the grid.
        grid: u64,
    },
    /// More fields than there are columns.
    #[error("the line holds {count} fields, but {} {expected} columns", named_by.names())]
    FieldCount {
        /// Fields on the line.
        count: usize,
        /// Columns named.
        expected: usize,
        /// What named them.
        named_by: NamedBy,
    },
    /// Too few fields to reach a column the scan uses.
    #[error("the line holds {count} field(s), but column '{name}' is field {field} ({} {expected} columns)", named_by.names())]
    TooFewFields {
        /// Fields on the line.
        count: usize,
        /// The last used column's name.
        name: String,
        /// Its 1-based position.
        field: usize,
        /// Columns named.
        expected: usize,
        /// What named them.
        named_by: NamedBy,
    },
    /// A line longer than [`MAX_LINE`](super::MAX_LINE) bytes (a serial log's lines are under 100): read no
    /// further, so that memory stays bounded.
    #[error("the line is longer than {limit} bytes: not a line of a scan")]
    LineTooLong {
        /// The limit, bytes.
        limit: usize,
    },
    /// Bytes that are not UTF-8 text.
    #[error("byte 0x{byte:02x} at column {column} is not text (UTF-8)")]
    NotText {
        /// The byte.
        byte: u8,
        /// Its 1-based column.
        column: usize,
    },
    /// The first line with content holds numbers and no columns were named.
    #[error(
        "the first line '{line}' is data, not a header naming the columns pan, tilt, distance"
    )]
    NoHeader {
        /// The line.
        line: String,
    },
    /// The header (or the column names given) lacks a column the scan needs, or names one
    /// twice.
    #[error(transparent)]
    Columns(#[from] ColumnsError),
    /// A header in the middle of the data that is not the scan's header.
    #[error("the line '{header}' is a header, but not the header '{first}' of line {first_line}")]
    OtherHeader {
        /// This line's columns.
        header: String,
        /// The scan's header.
        first: String,
        /// Its line.
        first_line: u64,
    },
    /// The column names given disagree with the header the input has.
    #[error("the header '{header}' disagrees with the columns given, '{columns}'")]
    ColumnsDisagree {
        /// The input's header.
        header: String,
        /// The names given.
        columns: String,
    },
    /// A column to select or split by that the header does not name.
    #[error("no column '{column}' (columns: {columns})")]
    NoSuchColumn {
        /// The column asked for.
        column: String,
        /// The columns there are.
        columns: String,
    },
    /// A unit in a header name that pantilt does not know.
    #[error("column '{column}' names the unit '{unit}', which is not one of {}", quantity.units())]
    UnknownUnit {
        /// The column.
        column: String,
        /// Its unit.
        unit: String,
        /// What the column measures.
        quantity: Quantity,
    },
    /// The pan and tilt columns name different angle units.
    #[error("columns '{first}' and '{second}' name different angle units")]
    UnitsDisagree {
        /// One column.
        first: String,
        /// The other.
        second: String,
    },
}

/// What is wrong with a list of column names.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ColumnsError {
    /// A needed column is missing.
    #[error("no '{missing}' column (columns: {columns})")]
    Missing {
        /// The column missing.
        missing: &'static str,
        /// The columns there are, joined with ", ".
        columns: String,
    },
    /// A column named for a role ([`ColumnName`](super::ColumnName)) that the header does not hold.
    #[error("no column '{name}' for the {role} (columns: {columns})")]
    NotThere {
        /// The name given.
        name: String,
        /// The role it was to fill.
        role: &'static str,
        /// The columns there are, joined with ", ".
        columns: String,
    },
    /// A column for an angle that the schedule gives.
    #[error(
        "the column '{column}' holds the {role}, which the schedule gives as its slow axis: \
         drop one (only the fast axis may be logged)"
    )]
    Scheduled {
        /// The column.
        column: String,
        /// `pan` or `tilt`.
        role: &'static str,
    },
    /// Two columns name the same role (`d` and `range` are both the distance).
    #[error("columns '{first}' and '{name}' both name the {role}")]
    Twice {
        /// The first column.
        first: String,
        /// The second.
        name: String,
        /// What both name.
        role: &'static str,
    },
}

/// What a text column measures, for its unit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Quantity {
    /// The distance: m, cm, mm.
    Distance,
    /// Pan and tilt: deg, rad.
    Angle,
    /// Time: s, ms, us, ns.
    Time,
}

impl Quantity {
    /// The units pantilt knows for it.
    pub fn units(self) -> &'static str {
        match self {
            Quantity::Distance => "m, cm, mm",
            Quantity::Angle => "deg, rad",
            Quantity::Time => "s, ms, us, ns",
        }
    }
}

/// What named a text scan's columns.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NamedBy {
    /// Its header.
    Header,
    /// The names given ([`crate::InputOptions::columns`]).
    Given,
}

impl NamedBy {
    fn names(self) -> &'static str {
        match self {
            NamedBy::Header => "the header names",
            NamedBy::Given => "the column names given name",
        }
    }
}

//! Rows of the report's tables moved between report.sqlite and the shared PostgreSQL database,
//! column by column as report.sqlite declares them (the two schemas agree: see
//! `migrations/postgres/0001_archive.sql` and the test that compares them). One statement text
//! serves both dialects: only the placeholders differ, and sqlx's query builder writes them.

use sqlx::{Database, QueryBuilder, Row};

/// A column's type as report.sqlite declares it (INTEGER, REAL, TEXT), which is also how its
/// values are bound in PostgreSQL (BIGINT, DOUBLE PRECISION, TEXT).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColumnType {
    Integer,
    Real,
    Text,
}

impl ColumnType {
    pub fn of_declared(declared: &str) -> Option<Self> {
        match declared.to_ascii_uppercase().as_str() {
            "INTEGER" | "BIGINT" => Some(ColumnType::Integer),
            "REAL" | "DOUBLE PRECISION" => Some(ColumnType::Real),
            "TEXT" => Some(ColumnType::Text),
            _ => None,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Column {
    pub name: String,
    pub ty: ColumnType,
}

/// One value, typed by its column (a NULL keeps its column's type: PostgreSQL checks it).
#[derive(Clone, Debug, PartialEq)]
pub enum Cell {
    Integer(Option<i64>),
    Real(Option<f64>),
    Text(Option<String>),
}

/// Rows of one table: its name, the columns, the rows' values.
pub type TableRows = (&'static str, Vec<Column>, Vec<Vec<Cell>>);

/// The report's tables in an order rows can be inserted in (each after the tables it refers
/// to), with the column that places a row under a video's result and what that column is.
pub const TABLES: [(&str, Under); 9] = [
    ("runs", Under::Run("id")),
    ("videos", Under::Video("id")),
    ("frames", Under::Video("video_id")),
    ("navigation", Under::Video("video_id")),
    ("objects", Under::Object("id")),
    ("detections", Under::Object("object_id")),
    ("crops", Under::Object("object_id")),
    ("steps", Under::Object("object_id")),
    ("classes", Under::Run("run_id")),
];

/// Which id a table's rows hang from, and in which column.
#[derive(Clone, Copy, Debug)]
pub enum Under {
    Run(&'static str),
    Video(&'static str),
    Object(&'static str),
}

impl Under {
    pub fn column(self) -> &'static str {
        match self {
            Under::Run(c) | Under::Video(c) | Under::Object(c) => c,
        }
    }
}

/// Columns a worker leaves for PostgreSQL to number (ids nothing refers to).
pub fn numbered_by_database(table: &str, column: &str) -> bool {
    table == "detections" && column == "id"
}

pub fn column_list(cols: &[Column]) -> String {
    cols.iter().map(|c| c.name.as_str()).collect::<Vec<_>>().join(", ")
}

/// Reads `cols` of a row by their types.
pub fn read_row<'r, R: Row>(row: &'r R, cols: &[Column]) -> Result<Vec<Cell>, sqlx::Error>
where
    usize: sqlx::ColumnIndex<R>,
    Option<i64>: sqlx::Decode<'r, R::Database> + sqlx::Type<R::Database>,
    Option<f64>: sqlx::Decode<'r, R::Database> + sqlx::Type<R::Database>,
    Option<String>: sqlx::Decode<'r, R::Database> + sqlx::Type<R::Database>,
{
    cols.iter()
        .enumerate()
        .map(|(i, c)| {
            Ok(match c.ty {
                ColumnType::Integer => Cell::Integer(row.try_get(i)?),
                ColumnType::Real => Cell::Real(row.try_get(i)?),
                ColumnType::Text => Cell::Text(row.try_get(i)?),
            })
        })
        .collect()
}

/// The most values bound in one statement (SQLite allows 32 766, PostgreSQL 65 535).
const MOST_BINDS: usize = 30_000;

/// INSERT statements for `rows` of `table`, as many rows in each as the bind limit allows.
pub fn inserts<DB: Database>(table: &str, cols: &[Column], rows: &[Vec<Cell>]) -> Vec<QueryBuilder<DB>>
where
    <DB as Database>::Arguments: Default,
    for<'t> Option<i64>: sqlx::Encode<'t, DB> + sqlx::Type<DB>,
    for<'t> Option<f64>: sqlx::Encode<'t, DB> + sqlx::Type<DB>,
    for<'t> Option<String>: sqlx::Encode<'t, DB> + sqlx::Type<DB>,
{
    let per = (MOST_BINDS / cols.len().max(1)).max(1);
    rows.chunks(per)
        .map(|chunk| {
            let mut q = QueryBuilder::<DB>::new(format!("INSERT INTO {table} ({}) ", column_list(cols)));
            q.push_values(chunk, |mut b, row| {
                for cell in row {
                    match cell {
                        Cell::Integer(v) => b.push_bind(*v),
                        Cell::Real(v) => b.push_bind(*v),
                        Cell::Text(v) => b.push_bind(v.clone()),
                    };
                }
            });
            q
        })
        .collect()
}

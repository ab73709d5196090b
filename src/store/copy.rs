//! Rows of the report's tables moved between report.sqlite and the shared PostgreSQL database,
//! column by column as report.sqlite declares them (the two schemas agree: see
//! `migrations/postgres/0001_archive.sql` and the test that compares them). One statement text
//! serves both dialects: only the placeholders differ, and sqlx's query builder writes them.

use std::path::Path;

use sqlx::sqlite::SqlitePool;
use sqlx::{Database, QueryBuilder, Row};

use super::StoreError;

/// A column's type as the SQLite file declares it (INTEGER, REAL, TEXT, BLOB), which is also
/// how its values are bound in PostgreSQL (BIGINT, DOUBLE PRECISION, TEXT, BYTEA).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ColumnType {
    Integer,
    Real,
    Text,
    Blob,
}

impl ColumnType {
    pub fn of_declared(declared: &str) -> Option<Self> {
        match declared.to_ascii_uppercase().as_str() {
            "INTEGER" | "BIGINT" => Some(ColumnType::Integer),
            "REAL" | "DOUBLE PRECISION" => Some(ColumnType::Real),
            "TEXT" => Some(ColumnType::Text),
            "BLOB" | "BYTEA" => Some(ColumnType::Blob),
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
    Blob(Option<Vec<u8>>),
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
    Option<Vec<u8>>: sqlx::Decode<'r, R::Database> + sqlx::Type<R::Database>,
{
    cols.iter()
        .enumerate()
        .map(|(i, c)| {
            Ok(match c.ty {
                ColumnType::Integer => Cell::Integer(row.try_get(i)?),
                ColumnType::Real => Cell::Real(row.try_get(i)?),
                ColumnType::Text => Cell::Text(row.try_get(i)?),
                ColumnType::Blob => Cell::Blob(row.try_get(i)?),
            })
        })
        .collect()
}

/// The most values bound in one statement (SQLite allows 32 766, PostgreSQL 65 535).
const MOST_BINDS: usize = 30_000;

/// INSERT statements for `rows` of `table`, as many rows in each as the bind limit allows; with
/// `upsert_on`, a row whose key column holds an existing value updates that row instead (the
/// same `ON CONFLICT … DO UPDATE` text in SQLite and PostgreSQL).
pub fn inserts<DB: Database>(table: &str, cols: &[Column], rows: &[Vec<Cell>], upsert_on: Option<&str>) -> Vec<QueryBuilder<DB>>
where
    <DB as Database>::Arguments: Default,
    for<'t> Option<i64>: sqlx::Encode<'t, DB> + sqlx::Type<DB>,
    for<'t> Option<f64>: sqlx::Encode<'t, DB> + sqlx::Type<DB>,
    for<'t> Option<String>: sqlx::Encode<'t, DB> + sqlx::Type<DB>,
    for<'t> Option<Vec<u8>>: sqlx::Encode<'t, DB> + sqlx::Type<DB>,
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
                        Cell::Blob(v) => b.push_bind(v.clone()),
                    };
                }
            });
            if let Some(key) = upsert_on {
                let set: Vec<String> = cols.iter().filter(|c| c.name != key).map(|c| format!("{0} = excluded.{0}", c.name)).collect();
                q.push(format!(" ON CONFLICT ({key}) DO UPDATE SET {}", set.join(", ")));
            }
            q
        })
        .collect()
}

fn sqlite_err(path: &Path) -> impl Fn(sqlx::Error) -> StoreError + '_ {
    move |e| StoreError::Db { path: path.to_owned(), cause: Box::new(e) }
}

/// The columns of `table` as the SQLite file at `path` (`pool`) declares them.
pub fn sqlite_columns(rt: &tokio::runtime::Runtime, pool: &SqlitePool, path: &Path, table: &str) -> Result<Vec<Column>, StoreError> {
    let rows: Vec<(String, String)> = rt
        .block_on(
            sqlx::query_as(sqlx::AssertSqlSafe(format!("SELECT name, type FROM pragma_table_info('{table}') ORDER BY cid")))
                .fetch_all(pool),
        )
        .map_err(sqlite_err(path))?;
    columns_of(path, table, rows)
}

/// Columns from (name, declared type) rows of `table` in the database `path` names.
pub fn columns_of(path: &Path, table: &str, rows: Vec<(String, String)>) -> Result<Vec<Column>, StoreError> {
    rows.into_iter()
        .map(|(name, declared)| match ColumnType::of_declared(&declared) {
            Some(ty) => Ok(Column { name, ty }),
            None => Err(StoreError::Invalid { path: path.to_owned(), reason: format!("{table}.{name}: a column of type {declared}") }),
        })
        .collect()
}

/// The rows of `table` whose `column` is above `floor`.
pub fn sqlite_rows_above(
    rt: &tokio::runtime::Runtime,
    pool: &SqlitePool,
    path: &Path,
    (table, cols): (&str, &[Column]),
    column: &str,
    floor: i64,
) -> Result<Vec<Vec<Cell>>, StoreError> {
    let sql = format!("SELECT {} FROM {table} WHERE {column} > ? ORDER BY {column}", column_list(cols));
    let rows = rt.block_on(sqlx::query(sqlx::AssertSqlSafe(sql)).bind(floor).fetch_all(pool)).map_err(sqlite_err(path))?;
    rows.iter().map(|r| read_row(r, cols).map_err(sqlite_err(path))).collect()
}

/// Inserts (or, with a key, upserts) every part's rows, in one transaction.
pub fn sqlite_insert(
    rt: &tokio::runtime::Runtime,
    pool: &SqlitePool,
    path: &Path,
    parts: &[TableRows],
    upsert_on: &dyn Fn(&str) -> Option<&'static str>,
) -> Result<(), StoreError> {
    rt.block_on(async {
        let mut tx = pool.begin().await?;
        for (table, cols, rows) in parts {
            for mut q in inserts::<sqlx::Sqlite>(table, cols, rows, upsert_on(table)) {
                q.build().execute(&mut *tx).await?;
            }
        }
        tx.commit().await
    })
    .map_err(sqlite_err(path))
}

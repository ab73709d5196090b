//! The class library (`--knowledge`): classes, their crops and features, carried between
//! inspections.

use std::path::{Path, PathBuf};

use sqlx::sqlite::{SqlitePool, SqliteRow};
use sqlx::Row;

use super::{open_sqlite, StoreError};

/// A crop kept in the library.
#[derive(Clone, Debug, PartialEq)]
pub struct StoredCrop {
    pub object_key: String,
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
    pub features: Vec<f64>,
    pub video: Option<String>,
    pub frame_index: Option<u64>,
    pub time_s: Option<f64>,
    /// The box's size in the picture ([`crate::track::box_size`]); `None` for crops stored
    /// before the library recorded it.
    pub box_size: Option<[f64; 2]>,
}

/// A class as stored.
#[derive(Clone, Debug, PartialEq)]
pub struct StoredClass {
    pub id: i64,
    pub name: String,
    pub created_at: String,
    pub first_video: Option<String>,
    pub first_time_s: Option<f64>,
    pub objects: u32,
    pub crops: Vec<StoredCrop>,
}

/// Class libraries: stamped 'VIPK'.
const KNOWLEDGE_KIND: super::Kind = super::Kind { app_id: 0x5649_504b, table: "classes", what: "a vip-review class library" };

/// The class library's database.
pub struct KnowledgeStore {
    pub(super) path: PathBuf,
    pub(super) rt: tokio::runtime::Runtime,
    pub(super) pool: SqlitePool,
}

static KNOWLEDGE_MIGRATIONS: sqlx::migrate::Migrator = sqlx::migrate!("./migrations/knowledge");

impl Drop for KnowledgeStore {
    fn drop(&mut self) {
        super::close_sqlite(&self.rt, &self.pool);
    }
}

impl KnowledgeStore {
    /// Opens (creating if missing) the library at `path` and brings its schema up to date.
    pub fn open(path: &Path) -> Result<Self, StoreError> {
        let (rt, pool) = open_sqlite(path, &KNOWLEDGE_MIGRATIONS, &KNOWLEDGE_KIND)?;
        Ok(KnowledgeStore { path: path.to_owned(), rt, pool })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn err(&self, e: impl std::error::Error + Send + Sync + 'static) -> StoreError {
        StoreError::Db { path: self.path.clone(), cause: Box::new(e) }
    }

    pub fn meta(&self, key: &str) -> Result<Option<String>, StoreError> {
        self.rt
            .block_on(sqlx::query("SELECT value FROM meta WHERE key = ?").bind(key).fetch_optional(&self.pool))
            .map_err(|e| self.err(e))?
            .map(|r| self.field(&r, 0, &format!("meta {key}")))
            .transpose()
    }

    pub fn set_meta(&self, key: &str, value: &str) -> Result<(), StoreError> {
        self.rt
            .block_on(
                sqlx::query("INSERT INTO meta(key, value) VALUES (?, ?) ON CONFLICT(key) DO UPDATE SET value = excluded.value")
                    .bind(key)
                    .bind(value)
                    .execute(&self.pool),
            )
            .map(|_| ())
            .map_err(|e| self.err(e))
    }

    /// Every class with its crops, by id. A damaged or hand-edited file can hold any type in
    /// any column (SQLite keeps what it is given): every value is checked, and one that does
    /// not fit is an error naming the file, the class and the column.
    pub fn classes(&self) -> Result<Vec<StoredClass>, StoreError> {
        self.rt.block_on(async {
            let rows = sqlx::query("SELECT id, name, created_at, first_video, first_time_s, objects FROM classes ORDER BY id").fetch_all(&self.pool).await.map_err(|e| self.err(e))?;
            let mut out = Vec::with_capacity(rows.len());
            for r in rows {
                let id: i64 = self.field(&r, 0, "a class's id")?;
                let what = |column: &str| format!("class {id}: {column}");
                let crops = sqlx::query("SELECT object_key, width, height, rgb, features, video, frame_index, time_s, box_size, box_long FROM crops WHERE class_id = ? ORDER BY id")
                    .bind(id)
                    .fetch_all(&self.pool)
                    .await
                    .map_err(|e| self.err(e))?
                    .into_iter()
                    .map(|c| {
                        let width: i64 = self.field(&c, 1, &what("a crop's width"))?;
                        let height: i64 = self.field(&c, 2, &what("a crop's height"))?;
                        let rgb: Vec<u8> = self.field(&c, 3, &what("a crop's pixels"))?;
                        let raw: Vec<u8> = self.field(&c, 4, &what("a crop's features"))?;
                        let size = crop_bytes(width, height);
                        if size != Some(rgb.len()) || !raw.len().is_multiple_of(8) {
                            return Err(StoreError::Invalid { path: self.path.clone(), reason: format!("class {id}: a crop's pixels or features have the wrong length") });
                        }
                        let frame_index: Option<i64> = self.field(&c, 6, &what("a crop's frame"))?;
                        Ok(StoredCrop {
                            object_key: self.field(&c, 0, &what("a crop's object"))?,
                            width: width as u32,
                            height: height as u32,
                            rgb,
                            features: raw.chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes"))).collect(),
                            video: self.field(&c, 5, &what("a crop's video"))?,
                            frame_index: frame_index.and_then(|v| u64::try_from(v).ok()),
                            time_s: self.field(&c, 7, &what("a crop's time"))?,
                            box_size: self.box_size_at(&c, 8, &what("a crop's box size"))?,
                        })
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                let objects: i64 = self.field(&r, 5, &what("objects"))?;
                out.push(StoredClass {
                    id,
                    name: self.field(&r, 1, &what("name"))?,
                    created_at: self.field(&r, 2, &what("created_at"))?,
                    first_video: self.field(&r, 3, &what("first_video"))?,
                    first_time_s: self.field(&r, 4, &what("first_time_s"))?,
                    objects: u32::try_from(objects).unwrap_or(0),
                    crops,
                });
            }
            Ok(out)
        })
    }

    /// Column `i` of `row` as a `T`, or an error naming the file and `what` the column holds.
    fn field<'r, T>(&self, row: &'r SqliteRow, i: usize, what: &str) -> Result<T, StoreError>
    where
        T: sqlx::Decode<'r, sqlx::Sqlite> + sqlx::Type<sqlx::Sqlite>,
    {
        row.try_get(i).map_err(|e| StoreError::Invalid { path: self.path.clone(), reason: format!("{what}: {e}") })
    }

    /// A crop's box size from its `box_size` and `box_long` columns, selected at `first` and
    /// the one after it (`None` for crops stored before they were recorded).
    fn box_size_at(&self, row: &SqliteRow, first: usize, what: &str) -> Result<Option<[f64; 2]>, StoreError> {
        Ok(match (self.field::<Option<f64>>(row, first, what)?, self.field::<Option<f64>>(row, first + 1, what)?) {
            (Some(a), Some(b)) => Some([a, b]),
            _ => None,
        })
    }

    /// Adds a class named `{prefix}-NNNN` with the next free number, with its crops, in one
    /// write transaction (so that reviews sharing the library at the same time never take the
    /// same name); returns its id and name.
    pub fn add_numbered_class(
        &self,
        prefix: &str,
        created_at: &str,
        first_video: Option<&str>,
        first_time_s: Option<f64>,
        crops: &[StoredCrop],
    ) -> Result<(i64, String), StoreError> {
        self.rt.block_on(async {
            let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await.map_err(|e| self.err(e))?;
            let mut next: u64 = sqlx::query("SELECT value FROM meta WHERE key = 'next_number'")
                .fetch_optional(&mut *tx)
                .await
                .map_err(|e| self.err(e))?
                .and_then(|r| r.try_get::<String, _>(0).ok()?.parse().ok())
                .unwrap_or(1);
            let name = loop {
                let name = format!("{prefix}-{next:04}");
                next += 1;
                let taken = sqlx::query("SELECT 1 FROM classes WHERE name = ?")
                    .bind(&name)
                    .fetch_optional(&mut *tx)
                    .await
                    .map_err(|e| self.err(e))?;
                if taken.is_none() {
                    break name;
                }
            };
            let id: i64 = sqlx::query(
                "INSERT INTO classes(name, created_at, first_video, first_time_s, objects) VALUES (?, ?, ?, ?, 1) RETURNING id",
            )
            .bind(&name)
            .bind(created_at)
            .bind(first_video)
            .bind(first_time_s)
            .fetch_one(&mut *tx)
            .await
            .map_err(|e| self.err(e))?
            .get(0);
            for c in crops {
                insert_crop(&mut tx, id, c).await.map_err(|e| self.err(e))?;
            }
            sqlx::query("INSERT INTO meta(key, value) VALUES ('next_number', ?) ON CONFLICT(key) DO UPDATE SET value = excluded.value")
                .bind(next.to_string())
                .execute(&mut *tx)
                .await
                .map_err(|e| self.err(e))?;
            tx.commit().await.map_err(|e| self.err(e))?;
            Ok((id, name))
        })
    }

    /// Adds crops to a class (a known object that also teaches) and counts an object more.
    pub fn add_object(&self, class_id: i64, crops: &[StoredCrop]) -> Result<(), StoreError> {
        self.rt.block_on(async {
            let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await.map_err(|e| self.err(e))?;
            sqlx::query("UPDATE classes SET objects = objects + 1 WHERE id = ?")
                .bind(class_id)
                .execute(&mut *tx)
                .await
                .map_err(|e| self.err(e))?;
            for c in crops {
                insert_crop(&mut tx, class_id, c).await.map_err(|e| self.err(e))?;
            }
            tx.commit().await.map_err(|e| self.err(e))
        })
    }

    /// Renames a class; the new name must be free.
    pub fn rename(&self, from: &str, to: &str) -> Result<(), StoreError> {
        let done = self.rt.block_on(sqlx::query("UPDATE classes SET name = ? WHERE name = ?").bind(to).bind(from).execute(&self.pool));
        match done {
            Ok(r) if r.rows_affected() == 1 => Ok(()),
            Ok(_) => Err(StoreError::Invalid { path: self.path.clone(), reason: format!("no class named '{from}'") }),
            Err(e) if e.to_string().contains("UNIQUE") => Err(StoreError::Invalid {
                path: self.path.clone(),
                reason: format!("a class named '{to}' exists already (merge them instead)"),
            }),
            Err(e) => Err(self.err(e)),
        }
    }

    /// Moves every crop and object of `from` into `into` and deletes `from`.
    pub fn merge(&self, from: &str, into: &str) -> Result<(), StoreError> {
        if from == into {
            return Err(StoreError::Invalid { path: self.path.clone(), reason: format!("cannot merge '{from}' into itself") });
        }
        self.rt.block_on(async {
            let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await.map_err(|e| self.err(e))?;
            let id = |name: &str| sqlx::query("SELECT id, objects FROM classes WHERE name = ?").bind(name.to_owned());
            let a = id(from).fetch_optional(&mut *tx).await.map_err(|e| self.err(e))?;
            let b = id(into).fetch_optional(&mut *tx).await.map_err(|e| self.err(e))?;
            let (Some(a), Some(b)) = (a, b) else {
                return Err(StoreError::Invalid {
                    path: self.path.clone(),
                    reason: format!("both classes must exist: '{from}', '{into}'"),
                });
            };
            let (ida, objects_a): (i64, i64) = (self.field(&a, 0, from)?, self.field(&a, 1, from)?);
            let idb: i64 = self.field(&b, 0, into)?;
            sqlx::query("UPDATE crops SET class_id = ? WHERE class_id = ?")
                .bind(idb)
                .bind(ida)
                .execute(&mut *tx)
                .await
                .map_err(|e| self.err(e))?;
            sqlx::query("UPDATE classes SET objects = objects + ? WHERE id = ?")
                .bind(objects_a)
                .bind(idb)
                .execute(&mut *tx)
                .await
                .map_err(|e| self.err(e))?;
            sqlx::query("DELETE FROM classes WHERE id = ?").bind(ida).execute(&mut *tx).await.map_err(|e| self.err(e))?;
            tx.commit().await.map_err(|e| self.err(e))
        })
    }

    /// Deletes a class with its crops; returns how many crops went.
    pub fn delete(&self, name: &str) -> Result<u64, StoreError> {
        self.rt.block_on(async {
            let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await.map_err(|e| self.err(e))?;
            let id: Option<i64> = sqlx::query_scalar("SELECT id FROM classes WHERE name = ?")
                .bind(name)
                .fetch_optional(&mut *tx)
                .await
                .map_err(|e| self.err(e))?;
            let Some(id) = id else {
                return Err(StoreError::Invalid { path: self.path.clone(), reason: format!("no class named '{name}'") });
            };
            let crops = sqlx::query("DELETE FROM crops WHERE class_id = ?")
                .bind(id)
                .execute(&mut *tx)
                .await
                .map_err(|e| self.err(e))?
                .rows_affected();
            sqlx::query("DELETE FROM classes WHERE id = ?").bind(id).execute(&mut *tx).await.map_err(|e| self.err(e))?;
            tx.commit().await.map_err(|e| self.err(e))?;
            Ok(crops)
        })
    }

    /// Computes every crop's features again with `f` and stores them, with `version` as the
    /// library's features version, in one write transaction: after a change of the feature
    /// definition the file holds one kind of vector only.
    pub fn recompute_features(&self, f: impl Fn(&[u8], Option<[f64; 2]>) -> Vec<f64>, version: &str) -> Result<usize, StoreError> {
        self.rt.block_on(async {
            let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await.map_err(|e| self.err(e))?;
            let rows = sqlx::query("SELECT id, rgb, box_size, box_long, width, height FROM crops")
                .fetch_all(&mut *tx)
                .await
                .map_err(|e| self.err(e))?;
            for r in &rows {
                let id: i64 = self.field(r, 0, "a crop's id")?;
                let what = format!("crop {id}");
                let rgb: Vec<u8> = self.field(r, 1, &what)?;
                let (width, height): (i64, i64) = (self.field(r, 4, &what)?, self.field(r, 5, &what)?);
                if crop_bytes(width, height) != Some(rgb.len()) {
                    return Err(StoreError::Invalid {
                        path: self.path.clone(),
                        reason: format!("{what}: its pixels have the wrong length"),
                    });
                }
                let bytes: Vec<u8> = f(&rgb, self.box_size_at(r, 2, &what)?).iter().flat_map(|v| v.to_le_bytes()).collect();
                sqlx::query("UPDATE crops SET features = ? WHERE id = ?")
                    .bind(bytes)
                    .bind(id)
                    .execute(&mut *tx)
                    .await
                    .map_err(|e| self.err(e))?;
            }
            sqlx::query(
                "INSERT INTO meta(key, value) VALUES ('features_version', ?) ON CONFLICT(key) DO UPDATE SET value = excluded.value",
            )
            .bind(version)
            .execute(&mut *tx)
            .await
            .map_err(|e| self.err(e))?;
            tx.commit().await.map_err(|e| self.err(e))?;
            Ok(rows.len())
        })
    }

    /// Counts an object labelled with a class.
    pub fn count_object(&self, class_id: i64) -> Result<(), StoreError> {
        self.add_object(class_id, &[])
    }
}

/// The bytes of a `width` × `height` RGB crop, if those are sizes a crop can have.
fn crop_bytes(width: i64, height: i64) -> Option<usize> {
    let (w, h) = (u32::try_from(width).ok()?, u32::try_from(height).ok()?);
    usize::try_from(w).ok()?.checked_mul(usize::try_from(h).ok()?)?.checked_mul(3)
}

async fn insert_crop(tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>, class_id: i64, c: &StoredCrop) -> Result<(), sqlx::Error> {
    let features: Vec<u8> = c.features.iter().flat_map(|v| v.to_le_bytes()).collect();
    sqlx::query("INSERT INTO crops(class_id, object_key, width, height, rgb, features, video, frame_index, time_s, box_size, box_long) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)")
        .bind(class_id)
        .bind(&c.object_key)
        .bind(c.width as i64)
        .bind(c.height as i64)
        .bind(&c.rgb)
        .bind(features)
        .bind(&c.video)
        .bind(c.frame_index.map(|v| v as i64))
        .bind(c.time_s)
        .bind(c.box_size.map(|v| v[0]))
        .bind(c.box_size.map(|v| v[1]))
        .execute(&mut **tx)
        .await?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn crop(key: &str, v: u8) -> StoredCrop {
        StoredCrop {
            object_key: key.into(),
            width: 2,
            height: 1,
            rgb: vec![v; 6],
            features: vec![v as f64, -1.5],
            video: Some("a.mp4".into()),
            frame_index: Some(3),
            time_s: Some(0.6),
            box_size: Some([0.1, 0.2]),
        }
    }

    #[test]
    fn classes_survive_reopening_and_can_be_renamed_and_merged() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("kb.sqlite");
        {
            let s = KnowledgeStore::open(&p).unwrap();
            let (_, a) = s
                .add_numbered_class("unknown", "2026-12-15T00:00:00Z", Some("a.mp4"), Some(1.0), &[crop("a#1", 1), crop("a#1", 2)])
                .unwrap();
            let (b, name) = s.add_numbered_class("unknown", "2026-12-15T00:00:00Z", None, None, &[crop("a#2", 3)]).unwrap();
            assert_eq!((a.as_str(), name.as_str()), ("unknown-0001", "unknown-0002"));
            s.add_object(b, &[crop("a#3", 4)]).unwrap();
        }
        let s = KnowledgeStore::open(&p).unwrap();
        let cs = s.classes().unwrap();
        assert_eq!(cs.len(), 2);
        assert_eq!(cs[0].crops, vec![crop("a#1", 1), crop("a#1", 2)]);
        assert_eq!((cs[1].objects, cs[1].crops.len()), (2, 2));
        assert_eq!(s.meta("next_number").unwrap().as_deref(), Some("3"));
        s.rename("unknown-0001", "crab").unwrap();
        assert!(matches!(s.rename("unknown-0002", "crab"), Err(StoreError::Invalid { .. })));
        assert!(matches!(s.rename("nothing", "x"), Err(StoreError::Invalid { .. })));
        s.merge("unknown-0002", "crab").unwrap();
        let cs = s.classes().unwrap();
        assert_eq!(cs.len(), 1);
        assert_eq!((cs[0].name.as_str(), cs[0].objects, cs[0].crops.len()), ("crab", 3, 4));
        // A class made from a false detection goes, with its crops; the numbering goes on.
        let (_, seabed) = s.add_numbered_class("unknown", "now", None, None, &[crop("a#9", 9), crop("a#9", 8)]).unwrap();
        assert_eq!(seabed, "unknown-0003");
        assert_eq!(s.delete(&seabed).unwrap(), 2);
        assert!(matches!(s.delete(&seabed), Err(StoreError::Invalid { .. })));
        assert_eq!(s.classes().unwrap().len(), 1);
        assert_eq!(s.add_numbered_class("unknown", "now", None, None, &[]).unwrap().1, "unknown-0004", "a deleted name is not reused");
    }

    #[test]
    fn reviews_sharing_a_library_at_the_same_time_never_take_the_same_class_name() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("kb.sqlite");
        KnowledgeStore::open(&p).unwrap();
        let names: Vec<String> = std::thread::scope(|sc| {
            let hs: Vec<_> = (0..4)
                .map(|t| {
                    let p = p.clone();
                    sc.spawn(move || {
                        let s = KnowledgeStore::open(&p).unwrap();
                        (0..5)
                            .map(|i| s.add_numbered_class("unknown", "now", None, None, &[crop(&format!("{t}#{i}"), i)]).unwrap().1)
                            .collect::<Vec<_>>()
                    })
                })
                .collect();
            hs.into_iter().flat_map(|h| h.join().unwrap()).collect()
        });
        let mut sorted = names.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), 20, "{names:?}");
        assert_eq!(KnowledgeStore::open(&p).unwrap().classes().unwrap().len(), 20);
    }

    #[test]
    fn a_file_that_is_not_a_library_is_named_in_the_error() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("notes.sqlite");
        std::fs::write(&p, b"these are my notes, not a database").unwrap();
        let err = KnowledgeStore::open(&p).err().expect("must fail");
        let e = err.to_string();
        assert!(e.contains("notes.sqlite") && e.contains("not an SQLite database"), "{e}");
        // SQLite's own error is kept (for a caller that wants it), and shown once: it is part of
        // the message, not a source a chain would print again.
        match &err {
            StoreError::NotSqlite { cause, .. } => assert!(cause.downcast_ref::<sqlx::Error>().is_some(), "{cause:?}"),
            other => panic!("{other:?}"),
        }
        assert!(std::error::Error::source(&err).is_none());
    }
}

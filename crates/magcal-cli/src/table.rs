//! A fleet's table on disk: CSV (the csv crate) or Parquet (the arrow and parquet crates), by
//! the file's extension; one row per log and magnetometer ([`magcal_io::fleet::Row`]), the
//! columns [`magcal_io::fleet::column_names`]. Written whole and atomically.

use std::path::Path;
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use arrow_array::{Array, ArrayRef, Float64Array, Int64Array, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema};
use magcal_io::fleet::{Cell, Row, column_names};

/// The table's format, by its extension.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Format {
    Csv,
    Parquet,
}

fn format(path: &Path) -> Result<Format> {
    match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
        Some("csv") => Ok(Format::Csv),
        Some("parquet") => Ok(Format::Parquet),
        _ => bail!("{}: expected a table ending .csv or .parquet", path.display()),
    }
}

/// Checks the table's name before any work.
pub fn check(path: &Path) -> Result<()> {
    format(path).map(|_| ())
}

/// Whether a column holds whole numbers ([`magcal_io::fleet::INTEGER_COLUMNS`]).
fn is_integer(column: usize) -> bool {
    magcal_io::fleet::INTEGER_COLUMNS.contains(&column_names()[column])
}

/// Whether a column holds text (else numbers).
fn is_text(column: usize) -> bool {
    // The row's own text, then method, fit, units; warnings last.
    matches!(column, 0..=3 | 9..=13) || column == column_names().len() - 1
}

/// The rows of an existing table; none when the file does not exist.
pub fn read(path: &Path) -> Result<Vec<Row>> {
    if !path.exists() {
        return Ok(Vec::new());
    }
    let name = path.display();
    let rows = match format(path)? {
        Format::Csv => read_csv(path).with_context(|| format!("{name}: not a magcal table"))?,
        Format::Parquet => read_parquet(path).with_context(|| format!("{name}: not a magcal table"))?,
    };
    Ok(rows)
}

fn read_csv(path: &Path) -> Result<Vec<Row>> {
    let mut reader = csv::Reader::from_path(path)?;
    let header: Vec<String> = reader.headers()?.iter().map(str::to_owned).collect();
    if header != column_names() {
        bail!(
            "its header is not the columns of a magcal table ({} expected, starting path,hash)",
            column_names().len()
        );
    }
    let mut rows = Vec::new();
    for (i, record) in reader.records().enumerate() {
        let record = record?;
        let cells: Vec<Cell> = record
            .iter()
            .enumerate()
            .map(|(c, v)| match (is_text(c), v.is_empty()) {
                (_, true) if is_text(c) => Cell::Text(None),
                (true, _) => Cell::Text(Some(v.to_owned())),
                (false, true) => Cell::Number(None),
                (false, false) => Cell::Number(v.parse().ok()),
            })
            .collect();
        let bad_number = cells.iter().zip(record.iter()).any(|(c, v)| *c == Cell::Number(None) && !v.is_empty());
        match Row::from_cells(&cells) {
            Some(row) if !bad_number => rows.push(row),
            _ => bail!("row {} (line {}) is not a row of the table", i + 1, i + 2),
        }
    }
    Ok(rows)
}

fn read_parquet(path: &Path) -> Result<Vec<Row>> {
    let file = std::fs::File::open(path)?;
    let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(file)?.build()?;
    let names = column_names();
    let mut rows = Vec::new();
    for batch in reader {
        let batch = batch?;
        let schema = batch.schema();
        let found: Vec<&str> = schema.fields().iter().map(|f| f.name().as_str()).collect();
        if found != names {
            bail!("its columns are not those of a magcal table");
        }
        for r in 0..batch.num_rows() {
            let cells: Vec<Cell> = (0..names.len())
                .map(|c| {
                    let column = batch.column(c);
                    match is_text(c) {
                        true => Cell::Text(
                            column
                                .as_any()
                                .downcast_ref::<StringArray>()
                                .filter(|a| a.is_valid(r))
                                .map(|a| a.value(r).to_owned()),
                        ),
                        // Whole numbers as integers (a table of an earlier version holds floats).
                        false => Cell::Number(match column.as_any().downcast_ref::<Int64Array>() {
                            Some(a) => a.is_valid(r).then(|| a.value(r) as f64),
                            None => column
                                .as_any()
                                .downcast_ref::<Float64Array>()
                                .filter(|a| a.is_valid(r))
                                .map(|a| a.value(r)),
                        }),
                    }
                })
                .collect();
            rows.push(Row::from_cells(&cells).with_context(|| format!("row {} is not a row of the table", r + 1))?);
        }
    }
    Ok(rows)
}

/// Adds the rows of a batch (`new`, made for the logs `redone`) to the table at `path`: under an
/// exclusive lock, the table read again as it is now (another batch may have written it since
/// this one began), its rows of other logs kept, the new ones put in, and the whole written
/// atomically. Two batches on one table then keep the rows of both.
pub fn update(path: &Path, new: &[Row]) -> Result<()> {
    let _lock = lock(path)?;
    let redone: std::collections::HashSet<&str> = new.iter().map(|r| r.path.as_str()).collect();
    let mut rows: Vec<Row> = read(path)?.into_iter().filter(|r| !redone.contains(r.path.as_str())).collect();
    rows.extend(new.iter().cloned());
    rows.sort_by(|a, b| a.path.cmp(&b.path).then(a.instance.cmp(&b.instance)));
    write(path, &rows)
}

/// An exclusive lock of a table, held until the file returned is closed: on Unix the lock of
/// its directory (nothing is left behind), elsewhere of a file `.NAME.lock` beside it.
fn lock(table: &Path) -> Result<std::fs::File> {
    {
        let dir = match table.parent() {
            Some(d) if !d.as_os_str().is_empty() => d,
            _ => Path::new("."),
        };
        let file = if cfg!(unix) {
            std::fs::File::open(dir)
        } else {
            let name = table.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            std::fs::OpenOptions::new().create(true).truncate(false).write(true).open(dir.join(format!(".{name}.lock")))
        }
        .with_context(|| format!("{}: cannot lock the table", table.display()))?;
        file.lock().with_context(|| format!("{}: cannot lock the table", table.display()))?;
        Ok(file)
    }
}

/// Writes `rows` to the table at `path`, whole and atomically.
pub fn write(path: &Path, rows: &[Row]) -> Result<()> {
    let bytes = match format(path)? {
        Format::Csv => csv_bytes(rows)?,
        Format::Parquet => parquet_bytes(rows)?,
    };
    Ok(magcal_io::output::write_atomically(path, &bytes)?)
}

fn csv_bytes(rows: &[Row]) -> Result<Vec<u8>> {
    let mut writer = csv::Writer::from_writer(Vec::new());
    writer.write_record(column_names())?;
    for row in rows {
        writer.write_record(row.cells().iter().map(|c| match c {
            Cell::Text(t) => t.clone().unwrap_or_default(),
            // Shortest round-trip form: the table reads back to the same bits.
            Cell::Number(n) => n.map(|v| v.to_string()).unwrap_or_default(),
        }))?;
    }
    writer.into_inner().map_err(|e| anyhow::anyhow!("{e}"))
}

fn parquet_bytes(rows: &[Row]) -> Result<Vec<u8>> {
    let names = column_names();
    let cells: Vec<Vec<Cell>> = rows.iter().map(Row::cells).collect();
    let fields: Vec<Field> = names
        .iter()
        .enumerate()
        .map(|(c, n)| {
            let kind = match (is_text(c), is_integer(c)) {
                (true, _) => DataType::Utf8,
                (false, true) => DataType::Int64,
                (false, false) => DataType::Float64,
            };
            Field::new(*n, kind, true)
        })
        .collect();
    let columns: Vec<ArrayRef> = (0..names.len())
        .map(|c| -> ArrayRef {
            match is_text(c) {
                true => Arc::new(StringArray::from_iter(cells.iter().map(|r| match &r[c] {
                    Cell::Text(t) => t.clone(),
                    Cell::Number(n) => n.map(|v| v.to_string()),
                }))),
                false if is_integer(c) => Arc::new(Int64Array::from_iter(cells.iter().map(|r| match &r[c] {
                    Cell::Number(n) => n.map(|v| v as i64),
                    Cell::Text(t) => t.as_deref().and_then(|t| t.parse().ok()),
                }))),
                false => Arc::new(Float64Array::from_iter(cells.iter().map(|r| match &r[c] {
                    Cell::Number(n) => *n,
                    Cell::Text(t) => t.as_deref().and_then(|t| t.parse().ok()),
                }))),
            }
        })
        .collect();
    let batch = RecordBatch::try_new(Arc::new(Schema::new(fields)), columns)?;
    let mut bytes = Vec::new();
    let props = parquet::file::properties::WriterProperties::builder()
        .set_compression(parquet::basic::Compression::ZSTD(parquet::basic::ZstdLevel::default()))
        .build();
    let mut writer = parquet::arrow::ArrowWriter::try_new(&mut bytes, batch.schema(), Some(props))?;
    writer.write(&batch)?;
    writer.close()?;
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use magcal_io::fleet::Fitted;

    #[test]
    fn csv_and_parquet_read_back_the_rows_they_were_written_with() {
        let calibrated = Row {
            path: "dev1/2026-01-01.csv".into(),
            hash: "0123".into(),
            options: "magcal 0.1.0 {\"a\", b}".into(),
            device: Some("dev1".into()),
            instance: Some(2),
            time: Some(1.767e9),
            samples: 1234,
            status: "accepted".into(),
            calibration: Some(Fitted {
                method: "ellipsoid".into(),
                fit: "full".into(),
                units: Some("uT".into()),
                matrix: [[1.0 / 3.0, 0.1, -0.2], [0.1, 0.9, 1e-17], [-0.2, 1e-17, 1.1]],
                offset: [12.5, -3.25, 0.1 + 0.2],
                field: 49.999_999_999_999_99,
                predicted: Some((0.01, 0.02)),
                sigma: Some([[0.1, 0.2, 0.3], [1e-3, 2e-3, 3e-3], [1e-4, 2e-4, 3e-4]]),
                coverage: Some(0.75),
                warnings: vec!["one, with a comma".into(), "two \"quoted\"".into()],
            }),
            ..Row::default()
        };
        let failed = Row {
            path: "bad.csv".into(),
            status: "failed".into(),
            reason: Some("line 3: expected 3 fields".into()),
            ..Row::default()
        };
        let rows = vec![calibrated, failed];
        let dir = std::env::temp_dir().join(format!("magcal-table-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for name in ["t.csv", "t.parquet"] {
            let path = dir.join(name);
            write(&path, &rows).unwrap();
            assert_eq!(read(&path).unwrap(), rows, "{name}");
        }
        std::fs::write(dir.join("other.csv"), "a,b\n1,2\n").unwrap();
        assert!(read(&dir.join("other.csv")).unwrap_err().to_string().contains("not a magcal table"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

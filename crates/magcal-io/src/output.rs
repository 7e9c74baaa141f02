//! Output files appear whole or not at all, and never at the cost of another file.
//!
//! An output is written to a temporary file beside its target, then renamed over it. Before
//! that, the target is checked: it must not be one of the files this run reads (same device and
//! inode, so hard links and other spellings of the path count), and if it exists it must be a
//! regular file, whose permissions the new file keeps. A symbolic link is followed: the file it
//! points to is replaced and the link stays. The temporary file is removed on every error, and on
//! a signal when the front end's handler calls [`remove_temporaries`].
//!
//! The inputs are the ones a front end registers ([`register_input`]); reading a log does not
//! register it (a library reads many files in one process and writes none of them). A front end
//! claims every output before any work ([`claim_output`]), so that a run that cannot write its
//! result (a missing or read-only directory, a read-only file, a device, an input, two outputs
//! on one file) is refused before it reads, fits or records anything.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use crate::error::{Error, Result};

/// The files this run reads, by identity ([`identity`]): an output may not replace one of them.
static INPUTS: Mutex<Vec<(FileId, PathBuf)>> = Mutex::new(Vec::new());
/// The outputs this run has claimed: the file each replaces ([`output_key`]) and its name as given.
static OUTPUTS: Mutex<Vec<(PathBuf, PathBuf)>> = Mutex::new(Vec::new());
/// The temporary files not yet committed, removed if the process is interrupted.
static TEMPORARIES: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// The list behind `mutex`; a thread that panicked holding it left it usable (a push or a removal
/// is never half done).
fn locked<T>(mutex: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    mutex.lock().unwrap_or_else(|e| e.into_inner())
}

/// What makes two paths the same file: (device, inode) on Unix, so that hard links and other
/// spellings count; elsewhere the canonical path (hard links then do not).
#[cfg(unix)]
type FileId = (u64, u64);
#[cfg(not(unix))]
type FileId = PathBuf;

#[cfg(unix)]
fn identity(_path: &Path, meta: &std::fs::Metadata) -> Option<FileId> {
    use std::os::unix::fs::MetadataExt;
    Some((meta.dev(), meta.ino()))
}

#[cfg(not(unix))]
fn identity(path: &Path, _meta: &std::fs::Metadata) -> Option<FileId> {
    std::fs::canonicalize(path).ok()
}

/// Records that this run reads `path`, so that no output replaces it.
/// `-` is standard input: the file it was redirected from, where the system can say (on Unix,
/// `/dev/stdin` leads to it), so that `… - -o log.csv < log.csv` cannot replace the log.
pub fn register_input(path: &Path) {
    let file = if cfg!(unix) && path.as_os_str() == "-" { Path::new("/dev/stdin") } else { path };
    if let Some(id) = std::fs::metadata(file).ok().and_then(|meta| identity(file, &meta)) {
        locked(&INPUTS).push((id, path.to_owned()));
    }
}

/// Removes every temporary file not yet committed: for a front end's signal handler, which
/// then exits (a drop would not run).
pub fn remove_temporaries() {
    for tmp in locked(&TEMPORARIES).drain(..) {
        let _ = std::fs::remove_file(tmp);
    }
}

/// Text from outside (a file name, a units label, a warning read from a file) as it may stand
/// in a comment of generated code or of a parameter file, in any of the languages magcal writes
/// (C, Rust, MATLAB, ArduPilot's and PX4's parameter files): one line, so no comment ends early
/// and no parameter line is added; every control, line-separating and direction-changing
/// character written as `\u{…}` (a name cannot then hide text or reorder it on screen); `\`
/// doubled, so the escapes read back unambiguously; and the comment delimiters `*/` and `/*`
/// broken, so a C block comment cannot be closed from inside.
pub fn one_line(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut previous = '\0';
    for c in text.chars() {
        let hidden = c.is_control()
            || matches!(c, '\u{200b}'..='\u{200f}' | '\u{2028}'..='\u{202e}' | '\u{2060}'..='\u{206f}' | '\u{feff}');
        match c {
            '\\' => out.push_str("\\\\"),
            _ if hidden => out.push_str(&format!("\\u{{{:x}}}", c as u32)),
            // `*/` and `/*` become `*\/` and `/\*`.
            '/' if previous == '*' => out.push_str("\\/"),
            '*' if previous == '/' => out.push_str("\\*"),
            _ => out.push(c),
        }
        previous = c;
    }
    out
}

/// Writes `bytes` to `path` through a temporary file in the same directory.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut file = AtomicFile::create(path)?;
    file.write_all(bytes).map_err(|e| write_error(path, e))?;
    file.commit()
}

/// The file an output at `path` replaces: `path`, or the file a symbolic link at `path` points
/// to; checked as the module documentation says.
fn target_of(path: &Path) -> Result<PathBuf> {
    let name = path.display().to_string();
    let refuse = |why: String| Error::Output { name: name.clone(), message: why.into() };
    let target = match std::fs::symlink_metadata(path) {
        Ok(meta) if meta.file_type().is_symlink() => std::fs::canonicalize(path)
            .map_err(|_| refuse("a symbolic link to a missing file: expected an output file".into()))?,
        _ => path.to_owned(),
    };
    match std::fs::metadata(&target) {
        Ok(meta) => {
            if !meta.is_file() {
                return Err(refuse("exists and is not a regular file: expected a new or regular output file".into()));
            }
            let inputs = locked(&INPUTS);
            let id = identity(&target, &meta);
            if let Some((_, input)) = inputs.iter().find(|(other, _)| Some(other) == id.as_ref()) {
                return Err(refuse(format!(
                    "is the input {}: expected an output file that is not read by this command",
                    input.display()
                )));
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(Error::writing(name, e)),
    }
    Ok(target)
}

/// Checks now that an output can be written at `path` and that no other output of this run
/// writes the same file: the checks [`AtomicFile::create`] makes, a read-only file refused (as
/// the shell would refuse it, also to root), and the directory shown writable by creating and
/// removing the temporary file there.
pub fn claim_output(path: &Path) -> Result<()> {
    let refuse = |why: String| Error::Output { name: path.display().to_string(), message: why.into() };
    if path.as_os_str() == "-" {
        // Where standard output may take the result, the front end does not claim `-`.
        return Err(refuse("is standard output: expected a file name for this output".into()));
    }
    let target = target_of(path)?;
    if let Ok(meta) = std::fs::metadata(&target)
        && (meta.permissions().readonly()
            || std::fs::OpenOptions::new()
                .write(true)
                .open(&target)
                .is_err_and(|e| e.kind() == std::io::ErrorKind::PermissionDenied))
    {
        return Err(refuse("is read-only: expected a file this user may write (chmod u+w, or another name)".into()));
    }
    let tmp = temporary_path(path, &target)?;
    File::create(&tmp).map_err(|e| Error::writing(path.display().to_string(), e))?;
    let _ = std::fs::remove_file(&tmp);
    let key = output_key(&target);
    let mut outputs = locked(&OUTPUTS);
    if let Some((_, other)) = outputs.iter().find(|(k, _)| *k == key) {
        return Err(refuse(format!(
            "is also the output {}: expected a different file for each output",
            other.display()
        )));
    }
    outputs.push((key, path.to_owned()));
    Ok(())
}

/// What makes two outputs the same file: the target in its canonical directory (the file may
/// not exist yet).
fn output_key(target: &Path) -> PathBuf {
    let dir = directory_of(target);
    let dir = std::fs::canonicalize(dir).unwrap_or_else(|_| dir.to_owned());
    target.file_name().map_or(dir.clone(), |name| dir.join(name))
}

fn directory_of(target: &Path) -> &Path {
    target.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."))
}

/// The longest file name most file systems take, in bytes.
const NAME_MAX: usize = 255;

/// The temporary file beside `target`: `.NAME.PID.tmp`, NAME shortened so that a legal name of
/// the target gives a legal temporary name.
fn temporary_path(path: &Path, target: &Path) -> Result<PathBuf> {
    let name = target.file_name().ok_or_else(|| Error::Output {
        name: path.display().to_string(),
        message: "not a file name: expected one".into(),
    })?;
    let name = name.to_string_lossy();
    let suffix = format!(".{}.tmp", std::process::id());
    let mut keep = name.len().min(NAME_MAX - 1 - suffix.len());
    while !name.is_char_boundary(keep) {
        keep -= 1;
    }
    Ok(directory_of(target).join(format!(".{}{suffix}", &name[..keep])))
}

/// A file that appears at its path only on [`commit`](Self::commit); dropped uncommitted, it
/// leaves nothing behind.
pub struct AtomicFile {
    /// The output as the user named it (for messages).
    path: PathBuf,
    /// The file the rename replaces.
    target: PathBuf,
    tmp: PathBuf,
    out: Option<BufWriter<File>>,
}

impl AtomicFile {
    /// Opens a temporary file beside the output's target.
    pub fn create(path: &Path) -> Result<Self> {
        let target = target_of(path)?;
        let tmp = temporary_path(path, &target)?;
        // Registered before it exists: a signal between the creation and the registration would
        // leave the file behind (removing one not yet made is harmless).
        locked(&TEMPORARIES).push(tmp.clone());
        let file = match File::create(&tmp) {
            Ok(file) => file,
            Err(e) => {
                locked(&TEMPORARIES).retain(|t| t != &tmp);
                return Err(Error::writing(path.display().to_string(), e));
            }
        };
        Ok(Self { path: path.to_owned(), target, tmp, out: Some(BufWriter::new(file)) })
    }

    /// Flushes, gives the file the permissions and (where this user may) the owner of the one it
    /// replaces, and moves it into place.
    pub fn commit(mut self) -> Result<()> {
        let out = self.out.take().expect("not yet committed");
        let file = out.into_inner().map_err(|e| e.into_error());
        let result = file
            .and_then(|f| {
                if let Ok(existing) = std::fs::metadata(&self.target) {
                    keep_owner(&f, &existing);
                    f.set_permissions(existing.permissions())?;
                }
                f.sync_all()
            })
            .and_then(|()| std::fs::rename(&self.tmp, &self.target));
        self.forget_temporary();
        if result.is_err() {
            let _ = std::fs::remove_file(&self.tmp);
        }
        result.map_err(|e| Error::writing(self.path.display().to_string(), e))
    }

    fn forget_temporary(&self) {
        locked(&TEMPORARIES).retain(|t| t != &self.tmp);
    }
}

/// Gives `file` the owner and group of the file it replaces, so that root writing a user's
/// output leaves it the user's; where this user may not, the new file stays this user's.
#[cfg(unix)]
fn keep_owner(file: &File, existing: &std::fs::Metadata) {
    use std::os::unix::fs::MetadataExt;
    let _ = std::os::unix::fs::fchown(file, Some(existing.uid()), Some(existing.gid()));
}

#[cfg(not(unix))]
fn keep_owner(_file: &File, _existing: &std::fs::Metadata) {}

/// A write error that names the output (a full disk says which file it could not write, whichever
/// writer, csv, mcap or plain, passes the error on).
fn naming(path: &Path) -> impl Fn(std::io::Error) -> std::io::Error + '_ {
    move |e| std::io::Error::new(e.kind(), Named { path: path.to_owned(), source: e })
}

/// A write error of an [`AtomicFile`], with the output's name.
#[derive(Debug)]
struct Named {
    path: PathBuf,
    source: std::io::Error,
}

impl std::fmt::Display for Named {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "cannot write {}: {}", self.path.display(), self.source)
    }
}

impl std::error::Error for Named {}

/// A write error of an output at `path` as this library's [`Error`]: named once, whether or not
/// the [`AtomicFile`] it passed through already named it.
pub fn write_error(path: &Path, e: std::io::Error) -> Error {
    let e = if e.get_ref().is_some_and(|inner| inner.is::<Named>()) {
        let kind = e.kind();
        match e.into_inner().map(|inner| inner.downcast::<Named>()) {
            Some(Ok(named)) => named.source,
            Some(Err(other)) => std::io::Error::new(kind, other),
            None => std::io::Error::from(kind),
        }
    } else {
        e
    };
    Error::writing(path.display().to_string(), e)
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.out.as_mut().expect("not yet committed").write(buf).map_err(naming(&self.path))
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.out.as_mut().expect("not yet committed").flush().map_err(naming(&self.path))
    }
}

impl std::io::Seek for AtomicFile {
    fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
        self.out.as_mut().expect("not yet committed").seek(pos).map_err(naming(&self.path))
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.out.take().is_some() {
            self.forget_temporary();
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

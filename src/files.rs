//! Files in and out, safely: inputs only from regular files, outputs written atomically, only over
//! regular files, through temporary names that are unique, short and cleaned up.
//!
//! Why each rule: a model path that is `/dev/zero` or a FIFO would be read forever (or block); an
//! output renamed over `/dev/null` replaces the device node; a temporary name built from the
//! output's own name pushes a legal 250-character name past the 255-byte limit; a killed run leaves
//! its temporary behind unless someone sweeps it.

use crate::error::{Error, Result};
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Prefix of every temporary file this crate writes: `.suav-<pid>-<n>.tmp`.
const TEMP_PREFIX: &str = ".suav-";
const TEMP_SUFFIX: &str = ".tmp";

fn not_regular(path: &Path, meta: &std::fs::Metadata) -> Error {
    Error::io(path, std::io::Error::new(std::io::ErrorKind::InvalidInput, format!("is {}, not a regular file", kind(meta))))
}

/// What a file is, in words.
fn kind(meta: &std::fs::Metadata) -> &'static str {
    let t = meta.file_type();
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_char_device() {
            return "a character device";
        }
        if t.is_block_device() {
            return "a block device";
        }
        if t.is_fifo() {
            return "a FIFO";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    if t.is_dir() {
        "a folder"
    } else if t.is_symlink() {
        "a symbolic link"
    } else if t.is_file() {
        "a regular file"
    } else {
        "a special file"
    }
}

/// Opens `path` for reading only if it is a regular file (checked on the opened handle, so it
/// cannot be swapped in between); returns it with its length. A FIFO is opened without blocking.
pub fn open_regular(path: &Path) -> Result<(File, u64)> {
    let mut options = std::fs::OpenOptions::new();
    options.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        // Without O_NONBLOCK, opening a FIFO waits for a writer that may never come.
        options.custom_flags(libc::O_NONBLOCK);
    }
    let file = options.open(path).map_err(|e| Error::io(path, e))?;
    let meta = file.metadata().map_err(|e| Error::io(path, e))?;
    if !meta.is_file() {
        return Err(not_regular(path, &meta));
    }
    Ok((file, meta.len()))
}

/// A regular file of at most `limit` bytes, whole (a file that grows past the limit while being
/// read is refused too: the read stops one byte past it).
pub fn read_limited(path: &Path, limit: u64) -> Result<Vec<u8>> {
    let (file, len) = open_regular(path)?;
    let too_big = |n: u64| Error::InvalidArgument(format!("{}: {n} bytes, more than such a file may hold ({limit})", path.display()));
    if len > limit {
        return Err(too_big(len));
    }
    let mut bytes = Vec::with_capacity(len as usize);
    std::io::Read::read_to_end(&mut std::io::Read::take(file, limit + 1), &mut bytes).map_err(|e| Error::io(path, e))?;
    if bytes.len() as u64 > limit {
        return Err(too_big(bytes.len() as u64));
    }
    Ok(bytes)
}

/// A path naming the same file as an open handle, so a library that opens by path reads the file
/// that was checked (`/proc/self/fd/N` on Linux; the path itself elsewhere).
pub fn reopenable_path(file: &File, path: &Path) -> PathBuf {
    #[cfg(target_os = "linux")]
    {
        use std::os::fd::AsRawFd;
        let fd = PathBuf::from(format!("/proc/self/fd/{}", file.as_raw_fd()));
        if fd.exists() {
            return fd;
        }
    }
    let _ = file;
    path.to_path_buf()
}

/// `(device, inode)` of an existing file, following links: two paths with the same id are one
/// file, whatever their spelling (`a.png`, `./a.png`, a hard link, a symbolic link).
pub fn file_id(path: &Path) -> Option<(u64, u64)> {
    let meta = std::fs::metadata(path).ok()?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        Some((meta.dev(), meta.ino()))
    }
    #[cfg(not(unix))]
    {
        let _ = meta;
        std::fs::canonicalize(path).ok().map(|p| (0, fnv(p.as_os_str().as_encoded_bytes())))
    }
}

#[cfg(not(unix))]
fn fnv(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3))
}

/// `path` with its folder made absolute and its links resolved as far as the folder exists, so
/// that two spellings of one output compare equal before either file exists.
pub fn normalize(path: &Path) -> PathBuf {
    let abs = if path.is_absolute() { path.to_path_buf() } else { std::env::current_dir().unwrap_or_default().join(path) };
    let mut existing = abs.clone();
    let mut rest = Vec::new();
    while !existing.exists() {
        match (existing.file_name().map(|n| n.to_os_string()), existing.parent()) {
            (Some(name), Some(parent)) => {
                rest.push(name);
                existing = parent.to_path_buf();
            }
            _ => return abs,
        }
    }
    let mut out = std::fs::canonicalize(&existing).unwrap_or(existing);
    out.extend(rest.iter().rev());
    out
}

static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// A temporary name in `dir`, unique across the processes and threads writing there (pid and a
/// process-wide counter), and short (under 40 bytes) whatever the final name's length.
fn temp_path(dir: &Path) -> PathBuf {
    let n = TEMP_COUNTER.fetch_add(1, Ordering::Relaxed);
    dir.join(format!("{TEMP_PREFIX}{}-{n}{TEMP_SUFFIX}", std::process::id()))
}

/// A temporary name in `dir` for an output written by something else (a GStreamer encoder), to be
/// renamed into place when complete; a killed run's is swept as [`write_atomic`]'s are.
pub fn temp_path_in(dir: &Path) -> PathBuf {
    sweep_once(dir);
    temp_path(dir)
}

/// Removes the temporary files in `dir` that were left by processes no longer running (a killed
/// run's). Files of running processes, and anything not named like ours, are left alone.
pub fn sweep_stale_temps(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(pid) = name.to_str().and_then(temp_owner) else { continue };
        if pid != std::process::id() && !process_alive(pid) && entry.file_type().is_ok_and(|t| t.is_file()) {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

/// [`sweep_stale_temps`] the first time this process writes into `dir`: a folder of many outputs
/// is listed once, not once per file.
fn sweep_once(dir: &Path) {
    static SWEPT: std::sync::Mutex<std::collections::BTreeSet<PathBuf>> = std::sync::Mutex::new(std::collections::BTreeSet::new());
    let key = normalize(dir);
    if SWEPT.lock().unwrap_or_else(|p| p.into_inner()).insert(key) {
        sweep_stale_temps(dir);
    }
}

/// Whether a file name is one of our temporary files (a [`write_atomic`] in progress, or a killed
/// run's left to sweep).
pub fn is_temp_name(name: &std::ffi::OsStr) -> bool {
    name.to_str().and_then(temp_owner).is_some()
}

/// The pid in a temporary name of ours.
fn temp_owner(name: &str) -> Option<u32> {
    let body = name.strip_prefix(TEMP_PREFIX)?.strip_suffix(TEMP_SUFFIX)?;
    let (pid, n) = body.split_once('-')?;
    n.parse::<u64>().ok()?;
    pid.parse().ok()
}

fn process_alive(pid: u32) -> bool {
    #[cfg(unix)]
    {
        // Signal 0 checks existence; EPERM means it exists under another user.
        // SAFETY: kill with signal 0 sends nothing.
        let r = unsafe { libc::kill(pid as libc::pid_t, 0) };
        r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
    }
    #[cfg(not(unix))]
    {
        let _ = pid;
        true
    }
}

/// Deletes a temporary file unless it was renamed into place.
struct TempGuard<'a> {
    path: &'a Path,
    done: bool,
}

impl Drop for TempGuard<'_> {
    fn drop(&mut self) {
        if !self.done {
            let _ = std::fs::remove_file(self.path);
        }
    }
}

/// Writes `bytes` to `path` atomically: into a new temporary file in the same folder, flushed to
/// disk, then renamed over `path`. A reader (or a crash) never sees a half-written file.
///
/// `path` must be absent or a regular file (a symbolic link is followed to its target, which must
/// be one): a device node, FIFO, socket or folder is refused, never replaced. Stale temporary
/// files of dead processes in the folder are swept the first time the process writes there.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let target = match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_symlink() => {
            let real = std::fs::canonicalize(path).map_err(|e| Error::io(path, e))?;
            let meta = std::fs::metadata(&real).map_err(|e| Error::io(path, e))?;
            if !meta.is_file() {
                return Err(not_regular(path, &meta));
            }
            real
        }
        Ok(m) if !m.is_file() => return Err(not_regular(path, &m)),
        _ => path.to_path_buf(),
    };
    if target.file_name().is_none() {
        return Err(Error::InvalidArgument(format!("{} is not a file path", path.display())));
    }
    let dir = target.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    sweep_once(dir);
    let tmp = temp_path(dir);
    let mut guard = TempGuard { path: &tmp, done: false };
    let written = std::fs::OpenOptions::new().write(true).create_new(true).open(&tmp).and_then(|mut f| {
        f.write_all(bytes)?;
        f.sync_all()
    });
    written.and_then(|()| std::fs::rename(&tmp, &target)).map_err(|e| Error::io(path, e))?;
    guard.done = true;
    // The rename is durable once the folder is flushed (best effort: not every system allows it).
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// The files one command reads and writes, checked together before anything is written, so that
/// no output is an input (a frame, a model, a dataset's file, a camera file, a cache), two outputs
/// are never one file, and an output is never a symbolic link, a device or a folder, nor in a folder
/// that does not exist. Every command's outputs go through it.
#[derive(Default)]
pub struct Io {
    inputs: Vec<PathBuf>,
    /// `(path, what it is: "the --json file", "a.land.png")`.
    outputs: Vec<(PathBuf, String)>,
    /// Folders the command makes before writing into them.
    folders: Vec<PathBuf>,
}

impl Io {
    /// A file the command reads.
    pub fn read(&mut self, path: impl Into<PathBuf>) -> &mut Io {
        self.inputs.push(path.into());
        self
    }

    /// Files the command reads.
    pub fn read_all<P: Into<PathBuf>>(&mut self, paths: impl IntoIterator<Item = P>) -> &mut Io {
        self.inputs.extend(paths.into_iter().map(Into::into));
        self
    }

    /// A folder the command will make (if missing) and write into.
    pub fn folder(&mut self, dir: impl Into<PathBuf>) -> &mut Io {
        self.folders.push(dir.into());
        self
    }

    /// A file the command writes; `what` names it in messages.
    pub fn write(&mut self, path: impl Into<PathBuf>, what: impl Into<String>) -> &mut Io {
        self.outputs.push((path.into(), what.into()));
        self
    }

    /// Every rule, on every output; the first broken one is the error.
    pub fn check(&self) -> Result<()> {
        use std::collections::HashMap;
        let input_paths: HashMap<PathBuf, &PathBuf> = self.inputs.iter().map(|p| (normalize(p), p)).collect();
        let input_ids: HashMap<(u64, u64), &PathBuf> = self.inputs.iter().filter_map(|p| Some((file_id(p)?, p))).collect();
        let folders: Vec<PathBuf> = self.folders.iter().map(|d| normalize(d)).collect();
        for d in &self.folders {
            if let Ok(m) = std::fs::metadata(d) {
                if !m.is_dir() {
                    return Err(Error::InvalidArgument(format!("{} is {}: expected a folder for the outputs", d.display(), kind(&m))));
                }
            }
        }
        let mut seen: HashMap<PathBuf, &str> = HashMap::new();
        for (path, what) in &self.outputs {
            let norm = normalize(path);
            if let Ok(m) = std::fs::symlink_metadata(path) {
                if m.file_type().is_symlink() {
                    return Err(Error::InvalidArgument(format!(
                        "output {} ({what}) is a symbolic link: refused (an output is written in place, never through a link)",
                        path.display()
                    )));
                }
                if !m.is_file() {
                    return Err(not_regular(path, &m));
                }
            }
            let clash = input_paths.get(&norm).copied().or_else(|| file_id(path).and_then(|id| input_ids.get(&id).copied()));
            if let Some(input) = clash {
                return Err(Error::InvalidArgument(format!(
                    "output {} ({what}) would overwrite the input {}; choose another output or rename the input",
                    path.display(),
                    input.display()
                )));
            }
            if let Some(other) = seen.get(&norm) {
                return Err(Error::InvalidArgument(format!("{other} and {what} would both write {}: choose other names", path.display())));
            }
            seen.insert(norm.clone(), what);
            let parent = norm.parent().map(Path::to_path_buf).unwrap_or_default();
            let made = folders.iter().any(|f| parent.starts_with(f));
            if !made {
                match std::fs::metadata(&parent) {
                    Ok(m) if m.is_dir() => {}
                    Ok(m) => return Err(Error::InvalidArgument(format!("{}: its folder is {}", path.display(), kind(&m)))),
                    Err(e) => {
                        return Err(Error::InvalidArgument(format!(
                            "{} ({what}): its folder {} cannot be used ({e}); make it first",
                            path.display(),
                            parent.display()
                        )))
                    }
                }
            }
        }
        Ok(())
    }
}

/// A file of lines written as they come (JSON lines, one per frame), so that a run stopped midway
/// keeps every line it finished: each line is one write, flushed to the file. The lines go into a
/// new temporary file, which replaces the target (atomically) when the first line is in; until
/// then the target is untouched, and a run that fails before its first line leaves it as it was.
pub struct LineFile {
    file: File,
    target: PathBuf,
    tmp: Option<PathBuf>,
}

impl LineFile {
    /// Opens the temporary file beside `path` (which must be absent or a regular file).
    pub fn create(path: &Path) -> Result<LineFile> {
        if let Ok(m) = std::fs::symlink_metadata(path) {
            if !m.is_file() {
                return Err(not_regular(path, &m));
            }
        }
        let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        sweep_once(dir);
        let tmp = temp_path(dir);
        let file = std::fs::OpenOptions::new().write(true).create_new(true).open(&tmp).map_err(|e| Error::io(path, e))?;
        Ok(LineFile { file, target: path.to_path_buf(), tmp: Some(tmp) })
    }

    /// Appends `line` and a newline, in one write; the first line puts the file in place.
    pub fn line(&mut self, line: &str) -> Result<()> {
        let mut bytes = Vec::with_capacity(line.len() + 1);
        bytes.extend_from_slice(line.as_bytes());
        bytes.push(b'\n');
        self.file.write_all(&bytes).and_then(|()| self.file.flush()).map_err(|e| Error::io(&self.target, e))?;
        self.place()
    }

    fn place(&mut self) -> Result<()> {
        if let Some(tmp) = self.tmp.take() {
            std::fs::rename(&tmp, &self.target).map_err(|e| {
                let _ = std::fs::remove_file(&tmp);
                Error::io(&self.target, e)
            })?;
        }
        Ok(())
    }

    /// Flushes to disk and puts the file in place (an empty one if no line came).
    pub fn finish(mut self) -> Result<()> {
        self.file.sync_all().map_err(|e| Error::io(&self.target, e))?;
        self.place()
    }
}

impl Drop for LineFile {
    fn drop(&mut self) {
        if let Some(tmp) = self.tmp.take() {
            let _ = std::fs::remove_file(tmp);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("safeuav-files-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn temporary_names_are_ours_short_and_unique() {
        let d = Path::new("/x");
        let (a, b) = (temp_path(d), temp_path(d));
        assert_ne!(a, b);
        let name = a.file_name().unwrap().to_str().unwrap();
        assert!(name.len() < 40, "{name}");
        assert_eq!(temp_owner(name), Some(std::process::id()));
        assert_eq!(temp_owner(".suav-12-x.tmp"), None);
        assert_eq!(temp_owner("model.safetensors"), None);
    }

    #[cfg(unix)]
    #[test]
    fn special_files_are_refused_both_ways() {
        let d = scratch("special");
        let fifo = d.join("fifo");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: a valid NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let e = write_atomic(&fifo, b"x").unwrap_err().to_string();
        assert!(e.contains("a FIFO, not a regular file"), "{e}");
        assert!(std::os::unix::fs::FileTypeExt::is_fifo(&std::fs::symlink_metadata(&fifo).unwrap().file_type()));
        let e = open_regular(&fifo).unwrap_err().to_string();
        assert!(e.contains("a FIFO"), "{e}");
        assert!(open_regular(Path::new("/dev/zero")).unwrap_err().to_string().contains("character device"));
        assert!(write_atomic(&d, b"x").unwrap_err().to_string().contains("a folder"));
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn links_are_followed_and_long_names_fit() {
        let d = scratch("links");
        let real = d.join("real.bin");
        std::fs::write(&real, b"old").unwrap();
        #[cfg(unix)]
        {
            let link = d.join("link.bin");
            std::os::unix::fs::symlink(&real, &link).unwrap();
            write_atomic(&link, b"new").unwrap();
            assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink(), "the link was replaced");
            assert_eq!(std::fs::read(&real).unwrap(), b"new");
            assert_eq!(file_id(&link), file_id(&real));
        }
        let long = d.join("n".repeat(250));
        write_atomic(&long, b"fits").unwrap();
        assert_eq!(std::fs::read(&long).unwrap(), b"fits");
        assert_eq!(normalize(&d.join("sub/../real.bin")).file_name(), Some(std::ffi::OsStr::new("real.bin")));
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn stale_temporaries_of_dead_processes_are_swept() {
        let d = scratch("sweep");
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        let stale = d.join(format!("{TEMP_PREFIX}{dead}-3{TEMP_SUFFIX}"));
        let alive = d.join(format!("{TEMP_PREFIX}{}-99999{TEMP_SUFFIX}", std::process::id()));
        let other = d.join(".suav-notes.tmp");
        for p in [&stale, &alive, &other] {
            std::fs::write(p, b"x").unwrap();
        }
        write_atomic(&d.join("out.bin"), b"y").unwrap();
        assert!(!stale.exists() && alive.exists() && other.exists());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn threads_saving_one_path_never_collide() {
        let d = scratch("race");
        let target = d.join("model.bin");
        std::thread::scope(|s| {
            for t in 0..8u8 {
                let target = &target;
                s.spawn(move || {
                    for _ in 0..20 {
                        write_atomic(target, &[t; 4096]).unwrap();
                    }
                });
            }
        });
        let bytes = std::fs::read(&target).unwrap();
        assert!(bytes.len() == 4096 && bytes.iter().all(|&b| b == bytes[0]), "a torn file");
        let left: Vec<_> = std::fs::read_dir(&d).unwrap().flatten().map(|e| e.file_name()).collect();
        assert_eq!(left.len(), 1, "{left:?}");
        std::fs::remove_dir_all(&d).unwrap();
    }
}

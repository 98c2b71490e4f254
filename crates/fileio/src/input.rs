//! Reading: regular files only, a size bound, a reader that refuses to go past it, and
//! paths named by one file (a task's demonstrations and images) kept inside that file's
//! folder tree.
//!
//! A path is looked at (`stat`, following symbolic links) before it is opened, so a FIFO is
//! never opened (opening one blocks until a writer comes) and a device such as `/dev/zero`
//! is refused rather than read for ever. The opened file is looked at again and must be the
//! same regular file. The size bound is checked on the metadata and again while reading, so
//! a file that grows is caught too.

use std::fmt;
use std::fs::{File, Metadata};
use std::io::{self, BufReader, Read};
use std::path::{Path, PathBuf};

/// What a path is, for messages ("is a FIFO (named pipe), not a regular file").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// A regular file: the only kind the tools read or replace.
    File,
    /// A directory.
    Directory,
    /// A symbolic link (only seen where links are not followed: output paths).
    Symlink,
    /// A FIFO (named pipe).
    Fifo,
    /// A character device (`/dev/zero`, `/dev/null`, a terminal).
    CharDevice,
    /// A block device (a disk).
    BlockDevice,
    /// A Unix socket.
    Socket,
    /// Anything else the OS reports.
    Other,
}

impl Kind {
    /// The kind of what `meta` describes.
    pub fn of(meta: &Metadata) -> Kind {
        use std::os::unix::fs::FileTypeExt;
        let t = meta.file_type();
        if t.is_file() {
            Kind::File
        } else if t.is_dir() {
            Kind::Directory
        } else if t.is_symlink() {
            Kind::Symlink
        } else if t.is_fifo() {
            Kind::Fifo
        } else if t.is_char_device() {
            Kind::CharDevice
        } else if t.is_block_device() {
            Kind::BlockDevice
        } else if t.is_socket() {
            Kind::Socket
        } else {
            Kind::Other
        }
    }
}

impl fmt::Display for Kind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Kind::File => "a regular file",
            Kind::Directory => "a directory",
            Kind::Symlink => "a symbolic link",
            Kind::Fifo => "a FIFO (named pipe)",
            Kind::CharDevice => "a character device",
            Kind::BlockDevice => "a block device",
            Kind::Socket => "a socket",
            Kind::Other => "not a regular file",
        })
    }
}

/// The identity of a file on its file system (device and inode): two paths name the same
/// file, hard links included, exactly when their ids are equal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FileId {
    dev: u64,
    ino: u64,
}

impl FileId {
    /// The id of what `meta` describes.
    pub fn of(meta: &Metadata) -> FileId {
        use std::os::unix::fs::MetadataExt;
        FileId {
            dev: meta.dev(),
            ino: meta.ino(),
        }
    }

    /// The id of the file at `path` (links followed); `None` when it cannot be looked at.
    pub fn of_path(path: &Path) -> Option<FileId> {
        std::fs::metadata(path).ok().map(|m| FileId::of(&m))
    }
}

/// Why an input file was not read. The messages read as a sentence about the path.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InputFileError {
    /// The OS refused to look at, open or read the file.
    #[error("cannot read {path}: {message}")]
    Io {
        /// The path as given (resolved against the naming file's folder).
        path: PathBuf,
        /// What the OS said.
        message: String,
    },
    /// A FIFO, device, directory or socket where a file is read.
    #[error("{path} is {kind}, not a regular file")]
    NotRegular {
        /// The path as given.
        path: PathBuf,
        /// What it is.
        kind: Kind,
    },
    /// A file larger than the bound for its kind.
    #[error("{path} is larger than {max} bytes, the most read for {what}")]
    TooLarge {
        /// The path as given.
        path: PathBuf,
        /// The bound, bytes.
        max: u64,
        /// What the file was read as (`a task file`, `a demonstration`).
        what: &'static str,
    },
    /// A path that leaves the naming file's folder tree (`..`, an absolute path, a symbolic
    /// link pointing out), and the user did not allow it.
    #[error(
        "{path} lies outside the task's folder {base} (by `..`, an absolute path or a symbolic link); files are read only from there unless you allow it (--allow-outside-task)"
    )]
    Outside {
        /// The path as given.
        path: PathBuf,
        /// The folder it must stay in.
        base: PathBuf,
    },
}

/// The size bound of one kind of input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReadLimit {
    /// Most bytes read.
    pub max_bytes: u64,
    /// What the file is read as, for messages (`a task file`).
    pub what: &'static str,
}

impl ReadLimit {
    /// Task files, arm descriptions, URDFs: text a person writes.
    pub const TEXT: ReadLimit = ReadLimit {
        max_bytes: 4 << 20,
        what: "a description file",
    };
    /// A demonstration CSV: streamed, so the bound is about time, not memory (a 1 GiB
    /// recording at 250 Hz of ten columns is more than a day of teaching).
    pub const DEMONSTRATION: ReadLimit = ReadLimit {
        max_bytes: 1 << 30,
        what: "a demonstration",
    };
    /// An occupancy PNG: compressed pixels, whose decoded size is bounded separately by a
    /// pixel budget.
    pub const IMAGE: ReadLimit = ReadLimit {
        max_bytes: 64 << 20,
        what: "an occupancy image",
    };
}

/// An open input: a buffered reader that fails once the bound is passed.
#[derive(Debug)]
pub struct Input {
    reader: BufReader<File>,
    left: u64,
    path: PathBuf,
    limit: ReadLimit,
    /// The file's identity, for the output policy.
    pub id: FileId,
    /// Its size when opened, bytes.
    pub len: u64,
}

impl Read for Input {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        if self.left == 0 {
            // One byte more than the bound means the file grew past it.
            let mut probe = [0u8; 1];
            return match self.reader.read(&mut probe)? {
                0 => Ok(0),
                _ => Err(io::Error::other(InputFileError::TooLarge {
                    path: self.path.clone(),
                    max: self.limit.max_bytes,
                    what: self.limit.what,
                })),
            };
        }
        let n = buf
            .len()
            .min(usize::try_from(self.left).unwrap_or(usize::MAX));
        let got = self.reader.read(&mut buf[..n])?;
        self.left -= got as u64;
        Ok(got)
    }
}

/// Opens `path` for reading under `limit`: it must be a regular file (links followed) no
/// larger than the bound.
pub fn open(path: &Path, limit: ReadLimit) -> Result<Input, InputFileError> {
    let io_err = |e: io::Error| InputFileError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let before = std::fs::metadata(path).map_err(io_err)?;
    check_meta(path, &before, limit)?;
    let file = File::open(path).map_err(io_err)?;
    let meta = file.metadata().map_err(io_err)?;
    check_meta(path, &meta, limit)?;
    if FileId::of(&meta) != FileId::of(&before) {
        return Err(InputFileError::Io {
            path: path.to_path_buf(),
            message: "the file was replaced while it was opened".to_string(),
        });
    }
    Ok(Input {
        reader: BufReader::new(file),
        left: limit.max_bytes,
        path: path.to_path_buf(),
        limit,
        id: FileId::of(&meta),
        len: meta.len(),
    })
}

fn check_meta(path: &Path, meta: &Metadata, limit: ReadLimit) -> Result<(), InputFileError> {
    match Kind::of(meta) {
        Kind::File => {}
        kind => {
            return Err(InputFileError::NotRegular {
                path: path.to_path_buf(),
                kind,
            });
        }
    }
    if meta.len() > limit.max_bytes {
        return Err(InputFileError::TooLarge {
            path: path.to_path_buf(),
            max: limit.max_bytes,
            what: limit.what,
        });
    }
    Ok(())
}

/// Reads all of a (small) text file under `limit`; invalid UTF-8 is an error.
pub fn read_to_string(path: &Path, limit: ReadLimit) -> Result<String, InputFileError> {
    let mut input = open(path, limit)?;
    let mut text = String::new();
    input
        .read_to_string(&mut text)
        .map_err(|e| error_of(path, e))?;
    Ok(text)
}

/// Reads all of a file as bytes under `limit`.
pub fn read_bytes(path: &Path, limit: ReadLimit) -> Result<Vec<u8>, InputFileError> {
    let mut input = open(path, limit)?;
    let mut bytes = Vec::new();
    input
        .read_to_end(&mut bytes)
        .map_err(|e| error_of(path, e))?;
    Ok(bytes)
}

/// The input error an I/O error of an [`Input`] stands for (the bound passed, or the OS's).
pub fn error_of(path: &Path, e: io::Error) -> InputFileError {
    if let Some(inner) = e.get_ref().and_then(|i| i.downcast_ref::<InputFileError>()) {
        return inner.clone();
    }
    InputFileError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Whether paths named in a file may leave that file's folder tree.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Containment {
    /// Only inside the folder tree (the default: a file passed around by others cannot read
    /// arbitrary files).
    #[default]
    Inside,
    /// Anywhere: the user said so explicitly.
    Anywhere,
}

/// `name` (as written in a file whose folder is `base`) resolved against `base`: the path to
/// show in messages and to open. With [`Containment::Inside`], the canonical path (links
/// resolved) must lie inside `base`'s canonical folder tree.
pub fn resolve(
    base: &Path,
    name: &str,
    containment: Containment,
) -> Result<PathBuf, InputFileError> {
    let joined = base.join(name);
    if containment == Containment::Anywhere {
        return Ok(joined);
    }
    let io_err = |p: &Path, e: io::Error| InputFileError::Io {
        path: p.to_path_buf(),
        message: e.to_string(),
    };
    let root = if base.as_os_str().is_empty() {
        Path::new(".")
    } else {
        base
    };
    let root = std::fs::canonicalize(root).map_err(|e| io_err(root, e))?;
    let target = std::fs::canonicalize(&joined).map_err(|e| io_err(&joined, e))?;
    if target.starts_with(&root) {
        Ok(joined)
    } else {
        Err(InputFileError::Outside {
            path: joined,
            base: if base.as_os_str().is_empty() {
                PathBuf::from(".")
            } else {
                base.to_path_buf()
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_regular_files_within_the_bound_are_read() {
        let dir = tempfile::tempdir().unwrap();
        let small = ReadLimit {
            max_bytes: 4,
            what: "a test file",
        };
        let f = dir.path().join("f.txt");
        std::fs::write(&f, "abcd").unwrap();
        assert_eq!(read_to_string(&f, small).unwrap(), "abcd");
        std::fs::write(&f, "abcde").unwrap();
        assert!(matches!(
            read_to_string(&f, small),
            Err(InputFileError::TooLarge { max: 4, .. })
        ));
        assert!(matches!(
            read_to_string(dir.path(), small),
            Err(InputFileError::NotRegular {
                kind: Kind::Directory,
                ..
            })
        ));
        assert!(matches!(
            read_to_string(Path::new("/dev/zero"), small),
            Err(InputFileError::NotRegular {
                kind: Kind::CharDevice,
                ..
            })
        ));
        let err = read_to_string(&dir.path().join("missing"), small).unwrap_err();
        assert!(err.to_string().contains("No such file"), "{err}");
    }

    #[test]
    fn paths_stay_inside_the_folder_unless_allowed() {
        let dir = tempfile::tempdir().unwrap();
        let base = dir.path().join("task");
        std::fs::create_dir(&base).unwrap();
        std::fs::write(base.join("a.csv"), "x").unwrap();
        std::fs::write(dir.path().join("out.csv"), "x").unwrap();
        std::os::unix::fs::symlink(dir.path().join("out.csv"), base.join("link.csv")).unwrap();
        assert!(resolve(&base, "a.csv", Containment::Inside).is_ok());
        let abs = dir.path().join("out.csv").display().to_string();
        for name in ["../out.csv", "link.csv", abs.as_str()] {
            let err = resolve(&base, name, Containment::Inside).unwrap_err();
            assert!(
                matches!(err, InputFileError::Outside { .. }),
                "{name}: {err}"
            );
            assert!(resolve(&base, name, Containment::Anywhere).is_ok());
        }
    }
}

//! The one file policy of the workspace: every file the tools read goes through [`input`]
//! (regular files only, a size bound, a bounded reader, paths kept inside a folder tree
//! unless the user allows otherwise), every file they write through [`output`] (never over
//! an input or anything that is not a regular file, all of a run's outputs renamed into
//! place together), and what messages quote from files or print as numbers through
//! [`text`].

#![warn(missing_docs)]

pub mod input;
pub mod output;
pub mod text;

pub use input::{FileId, InputFileError, Kind, ReadLimit};
pub use output::{OutputError, OutputSet};
pub use text::{Count, Num, excerpt, join_causes, line_at};

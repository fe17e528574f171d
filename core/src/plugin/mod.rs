//! Components from outside core: the registry that plugins linked at build time fill, and
//! systems (and their learning problem) loaded at run time from a shared library.

pub mod dynamic;
pub mod dynamic_problem;
pub mod registry;

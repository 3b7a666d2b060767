//! Placeholder: the bundled SITL (issue 3) is being built here.

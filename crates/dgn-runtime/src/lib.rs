//! Placeholder: the learned-policy runtime (issue 5) is being built here.

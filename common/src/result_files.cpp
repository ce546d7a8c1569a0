// STUB: being implemented.

"""Image descriptors from real images: a weight-free descriptor, a CNN extractor, a cache."""

"""rainbake on a Ray cluster: frame ranges of `rainbake render` and windows of
`rainbake extract` fanned out as Ray tasks, each running the `rainbake` binary.

Frame t of a render is a pure function of (seed, t), so a range splits into tasks of K
frames that any worker can run in any order; the output is the same bytes as one
`rainbake render` of the whole range. See docs/farm.md.
"""

__version__ = "0.1.0"

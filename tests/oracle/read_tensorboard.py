"""TensorBoard 2.20.0 as the test oracle for agent::metrics (run with a Python that has tensorboard).

Usage: read_tensorboard.py LOGDIR TAG

Loads every event file in LOGDIR (e.g. a run's `tb/` directory) with TensorBoard's own
EventAccumulator, keeping all scalars, and prints the TAG series as JSON `[[step, value], ...]`
in the order TensorBoard returns it. Exits 1 with a message on stderr if TAG is absent.
"""

import json
import sys

from tensorboard.backend.event_processing.event_accumulator import SCALARS, EventAccumulator


def main():
    if len(sys.argv) != 3:
        sys.exit("usage: read_tensorboard.py LOGDIR TAG")
    logdir, tag = sys.argv[1], sys.argv[2]
    acc = EventAccumulator(logdir, size_guidance={SCALARS: 0})
    acc.Reload()
    tags = acc.Tags()[SCALARS]
    if tag not in tags:
        sys.exit(f"tag {tag!r} not in {logdir}; scalar tags: {tags}")
    print(json.dumps([[e.step, e.value] for e in acc.Scalars(tag)]))


if __name__ == "__main__":
    main()

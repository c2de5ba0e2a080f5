"""seeme-bag: inspect and repair rosbag2 folders (sqlite3 or MCAP) without ROS.

``seeme-bag info BAG``: topics, types, message counts and span, or what is wrong with a damaged bag.
``seeme-bag reindex BAG``: rebuild a bag that did not close (no metadata.yaml after a SIGKILL or power loss, a garbage
metadata.yaml, an MCAP truncated mid-way) from everything still readable: the complete MCAP chunks or the committed
sqlite3 rows (as ``ros2 bag reindex``, but it also rewrites a storage file that lost its end). The damaged files are
kept beside the new ones with the suffix ``.damaged`` unless --delete-damaged.

Exit codes: 0 done (or nothing to do), 2 not a bag or nothing readable.
"""

from __future__ import annotations

import argparse
import sys

from seeme_ros.data import bags


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog="seeme-bag", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    info = sub.add_parser("info", help="topics, counts and span of a bag, or what is wrong with it")
    info.add_argument("bag", help="rosbag2 folder (or .mcap / .db3 file)")
    info.add_argument("--salvage", action="store_true", help="show what a damaged bag still holds")
    re = sub.add_parser("reindex", help="rebuild a damaged bag folder from what it still holds")
    re.add_argument("bag", help="rosbag2 folder")
    re.add_argument("--force", action="store_true", help="rebuild even a bag that looks complete")
    re.add_argument("--delete-damaged", action="store_true",
                    help="delete the damaged storage file and metadata.yaml instead of keeping them as *.damaged")
    return p.parse_args(argv)


def info(path: str, salvage: bool = False) -> int:
    with bags.BagReader(path, salvage=salvage) as r:
        if r.salvaged is not None:
            print(f"seeme-bag: {r.problem.split(';')[0]}; salvaged {r.salvaged.summary()}")
        topics = r.topics()
        span = (r.end_ns - r.start_ns) / 1e9 if topics and r.end_ns > r.start_ns else 0.0
        print(f"{path}: {bags.storage_of(path)}, {sum(t.count for t in topics.values())} messages, {span:.3f} s")
        for t in sorted(topics.values(), key=lambda t: t.topic):
            durability = t.qos[0].durability.name.lower() if t.qos else "?"
            print(f"  {t.topic}  {t.msgtype}  {t.count}  ({durability})")
    return 0


def reindex(path: str, force: bool, delete_damaged: bool) -> int:
    problem = bags.diagnose(path)
    if problem is None and not force:
        print(f"seeme-bag: {path} is complete; nothing to do (--force rebuilds it anyway)")
        return 0
    if problem is not None:
        print(f"seeme-bag: {problem.split(';')[0]}")
    rec = bags.reindex(path, keep_original=not delete_damaged)
    print(f"seeme-bag: rebuilt {path}: {rec.summary()}")
    if not delete_damaged:
        print(f"seeme-bag: the damaged files are kept in {path} as *.damaged; delete them once the bag is checked")
    return 0


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        if args.command == "info":
            return info(args.bag, args.salvage)
        return reindex(args.bag, args.force, args.delete_damaged)
    except bags.BagError as exc:
        print(f"seeme-bag: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

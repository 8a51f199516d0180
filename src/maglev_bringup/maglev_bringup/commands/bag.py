"""``./maglev bag recover|info|merge``: the recorder's bags as files.

Thin: the logic is :mod:`maglev_analysis.bagtools` (docs/recording.md).

- ``recover DIR``: rewrite the complete chunks of files cut short (SIGKILL,
  power loss) into ``<file>.recovered.mcap``, rebuild ``metadata.yaml``;
  prints what was recovered and what was lost;
- ``info DIR``: topics, counts, duration, messages lost upstream and dropped
  by the recorder; whether the bag needs recovery;
- ``merge DIR OUT``: one MCAP file with the schemas embedded (Foxglove).

Exit status 0; 1 from ``info`` when the bag needs recovery; 2 on bad
arguments or a bag that cannot be read.
"""

from __future__ import annotations

import argparse
import json
import sys
from datetime import datetime, timezone

HELP = "recorder bags: recover a bag cut short by a crash, info (topics, counts, losses), merge into one MCAP"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="verb", required=True, metavar="{recover,info,merge}")
    p = sub.add_parser("recover", help="make a bag whose last file was cut short readable again")
    p.add_argument("bag", help="bag directory (its recorder stopped)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p = sub.add_parser("info", help="topics, counts, duration, messages lost")
    p.add_argument("bag", help="bag directory")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p = sub.add_parser("merge", help="write the whole bag as one MCAP file")
    p.add_argument("bag", help="bag directory (complete, or recovered)")
    p.add_argument("output", help="the new .mcap file")
    p.add_argument("--json", action="store_true", help="print the result as JSON")


def _time(ns: int) -> str:
    if ns < 365 * 86400 * 10**9:  # within a year of the epoch: the simulated clock
        return f"{ns / 1e9:.3f} s (simulated time)"
    return datetime.fromtimestamp(ns / 1e9, tz=timezone.utc).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3] + " UTC"


def _print_recover(r: dict) -> None:
    if not r["changed"]:
        print(f"{r['bag']}: complete, nothing to recover ({r['files']} files, "
              f"{r['message_count']} messages)")
        return
    for x in r["recovered"]:
        span = (f"{_time(x['first_ns'])} .. {_time(x['last_ns'])}" if x["messages"] else "no message")
        print(f"{x['original']} ({x['size']} bytes): {x['messages']} messages in {x['chunks']} complete "
              f"chunks recovered into {x['output']} ({span})")
        print(f"  lost: the last {x['lost_bytes']} bytes ({x['error']}): the messages the recorder "
              f"had not written as a complete chunk")
        for topic, n in sorted(x["per_topic"].items()):
            print(f"  {topic}: {n}")
    print(f"{r['bag']}: metadata.yaml rebuilt from {r['files']} files: {r['message_count']} messages, "
          f"{r['duration_s']:.3f} s, last message {_time(r['end_ns'])} (previous metadata.yaml.orig kept)")


def _print_info(i: dict) -> None:
    state = "complete" if i["complete"] else "NEEDS RECOVERY: " + "; ".join(i["problems"])
    print(f"bag {i['bag']}: {state}")
    print(f"  files     {i['files']}" + (f" ({len(i['recovered'])} recovered)" if i["recovered"] else ""))
    print(f"  messages  {i['message_count']}")
    print(f"  start     {_time(i['start_ns'])}")
    print(f"  duration  {i['duration_s']:.3f} s")
    rec = i["recorder"]
    if rec:
        print(f"  recorder  {rec.get('received', '?')} received, {rec.get('dropped', '?')} dropped by the "
              f"recorder, {rec.get('middleware_gaps', '?')} lost upstream (seq gaps) [{rec['source']}]")
    else:
        print("  recorder  no counters in the bag")
    width = max((len(t) for t in i["topics"]), default=5)
    for topic, t in sorted(i["topics"].items()):
        per = (rec or {}).get("topics", {}).get(topic)
        extra = f"  (dropped {per.get('dropped', 0)}, lost upstream {per.get('gaps', 0)})" if per else ""
        print(f"  {topic:<{width}}  {t['count']:>9}  {t['type']}{extra}")
    if not i["complete"]:
        print(f"  run `./maglev bag recover {i['bag']}` to make the cut files readable")


def run(args: argparse.Namespace) -> int:
    from maglev_analysis import bagtools

    try:
        if args.verb == "recover":
            result = bagtools.recover(args.bag)
            show = _print_recover
        elif args.verb == "info":
            result = bagtools.bag_info(args.bag)
            show = _print_info
        else:
            result = bagtools.merge(args.bag, args.output)

            def show(r):
                print(f"{r['output']}: {r['message_count']} messages of {len(r['topics'])} topics "
                      f"from {r['files']} files")
    except (FileNotFoundError, FileExistsError, ValueError, OSError) as exc:
        print(f"bag {args.verb}: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result))
    else:
        show(result)
    return 1 if args.verb == "info" and not result["complete"] else 0

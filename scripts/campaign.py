"""Robustness campaigns: many flights of a base scenario under disturbances and faults, on a Dask cluster.

    aerobat-campaign --campaign campaigns/lateral_gust.yaml --out results/lateral_gust [--workers N]
    aerobat-campaign --campaign FILE --out DIR --scheduler tcp://HOST:8786

The campaign file names a base scenario and its variations (aerobat_drake/studies/campaign_file.py,
docs/campaigns.md); a bad one is rejected with the field named before any flight starts. Without --scheduler the
flights run on a LocalCluster of N worker processes (default: one per core). Each flight's result is written
to DIR/flights/<id>.json the moment it finishes; run the same command again to resume a campaign that was
stopped. At the end: DIR/flights.csv, DIR/summary.json, DIR/summary.md and the plots DIR/*.png.
"""

import argparse
import sys
from pathlib import Path

from aerobat_drake.studies.campaign import campaign_client, flight_file, run_campaign
from aerobat_drake.studies.campaign_file import load_campaign
from aerobat_drake_scripts.cli import command


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, not {value}")
    return value


@command
def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--campaign", type=Path, required=True, help="campaign YAML")
    parser.add_argument("--out", type=Path, required=True, help="output folder (resumed if it holds flights)")
    cluster = parser.add_mutually_exclusive_group()
    cluster.add_argument("--scheduler", help="address of a running Dask scheduler (default: a LocalCluster)")
    cluster.add_argument("--workers", type=positive_int, default=None,
                         help="worker processes of the LocalCluster (default: one per core)")
    args = parser.parse_args(argv)
    campaign = load_campaign(args.campaign)
    done = sum(flight_file(args.out, flight).exists() for flight in campaign.flights)
    print(f"{args.campaign}: {len(campaign.flights)} flights, {done} already in {args.out}", file=sys.stderr)
    try:
        with campaign_client(args.scheduler, args.workers) as client:
            summary = run_campaign(campaign, args.out, client)
    except KeyboardInterrupt:  # the cluster is closed on the way out
        print(f"interrupted: the finished flights are in {args.out}/flights; run the same command again to "
              "resume", file=sys.stderr)
        raise SystemExit(130) from None
    print((args.out / "summary.md").read_text())
    print(f"wrote {args.out}/ ({summary['finished']} of {summary['flights']} flights)")


if __name__ == "__main__":
    main()

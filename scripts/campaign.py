"""Robustness campaigns: many flights of a base scenario under disturbances and faults, on a Dask cluster.

    aerobat-campaign --campaign campaigns/lateral_gust.yaml --out results/lateral_gust [--workers N]
    aerobat-campaign --campaign FILE --out DIR --workers N --tls
    aerobat-campaign --campaign FILE --out DIR --scheduler tls://HOST:8786 --tls-ca-file CA.pem --tls-cert CERT.pem \
        --tls-key KEY.pem

The campaign file names a base scenario and its variations (aerobat_drake/studies/campaign_file.py,
docs/campaigns.md); a bad one is rejected with the field named before any flight starts. Without --scheduler the
flights run on a LocalCluster of N worker processes (default: one per core) on the loopback, with --tls
authenticated by a certificate made for the run. A running scheduler is reached over TLS at a tls:// address
(the certificate files, or Dask's distributed.comm.tls configuration); a plain address of another machine is
refused before any connection unless --insecure is given (aerobat_drake/studies/cluster.py). Each flight's result is written
to DIR/flights/<id>.json the moment it finishes; run the same command again to resume a campaign that was
stopped. At the end: DIR/flights.csv, DIR/summary.json, DIR/summary.md and the plots DIR/*.png.
"""

import argparse
import sys
from pathlib import Path

from aerobat_drake.studies.campaign import flight_file, run_campaign
from aerobat_drake.studies.campaign_file import load_campaign
from aerobat_drake.studies.cluster import TlsFiles, campaign_client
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
    security = parser.add_argument_group("security", "who may join the cluster (aerobat_drake/studies/cluster.py)")
    security.add_argument("--tls", action="store_true",
                          help="the LocalCluster's scheduler, workers and client authenticate each other with a "
                               "temporary certificate")
    security.add_argument("--tls-ca-file", type=Path, help="with --scheduler tls://...: the CA certificate (PEM)")
    security.add_argument("--tls-cert", type=Path, help="with --scheduler tls://...: this client's certificate (PEM)")
    security.add_argument("--tls-key", type=Path,
                          help="with --scheduler tls://...: this client's private key (PEM; default: in --tls-cert)")
    security.add_argument("--insecure", action="store_true",
                          help="accept a --scheduler on another machine without TLS (unencrypted, unauthenticated)")
    args = parser.parse_args(argv)
    if (args.tls_ca_file is None) != (args.tls_cert is None) or (args.tls_key is not None and args.tls_cert is None):
        parser.error("--tls-ca-file and --tls-cert go together (and --tls-key with them)")
    tls_files = None if args.tls_cert is None else TlsFiles(args.tls_ca_file, args.tls_cert, args.tls_key)
    campaign = load_campaign(args.campaign)
    done = sum(flight_file(args.out, flight).exists() for flight in campaign.flights)
    print(f"{args.campaign}: {len(campaign.flights)} flights, {done} already in {args.out}", file=sys.stderr)
    try:
        with campaign_client(args.scheduler, args.workers, args.tls, tls_files, args.insecure) as client:
            summary = run_campaign(campaign, args.out, client)
    except KeyboardInterrupt:  # the cluster is closed on the way out
        print(f"interrupted: the finished flights are in {args.out}/flights; run the same command again to "
              "resume", file=sys.stderr)
        raise SystemExit(130) from None
    print((args.out / "summary.md").read_text())
    print(f"wrote {args.out}/ ({summary['finished']} of {summary['flights']} flights)")


if __name__ == "__main__":
    main()

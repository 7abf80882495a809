"""The Dask cluster a campaign flies on, and who may join it.

Two kinds (`campaign_client`):

- a LocalCluster on this machine (the default), its scheduler and workers listening on the loopback
  (127.0.0.1) only. Any process on the machine can still connect to it; with `tls=True` the scheduler, the
  workers and the client authenticate each other (and encrypt their traffic) with a certificate made in
  memory for this run alone (distributed.security.Security.temporary(), which needs `cryptography`).
- a running scheduler at an address (`scheduler_security` decides first how to reach it). A ``tls://``
  address is reached with TLS: the certificate files given (`TlsFiles`), or else Dask's own configuration
  (distributed.comm.tls.ca-file, distributed.comm.tls.client.cert and .key). Any other address is plain TCP,
  neither encrypted nor authenticated, and is accepted only on this machine (`is_loopback_address`) or when
  the user says `insecure`.

"On this machine" is decided from the address alone, without a DNS lookup or any connection: an IP literal
of the loopback (127.0.0.0/8, ::1, ::ffff:127.x.x.x) or the name ``localhost`` (which RFC 6761 reserves for
the loopback); every other host name, and 0.0.0.0, counts as another machine.
"""

import contextlib
import dataclasses
import ipaddress
import os
from pathlib import Path

from distributed import Client, LocalCluster
from distributed.comm.addressing import parse_address, parse_host_port
from distributed.security import Security

from aerobat_drake.config import ConfigError

ENCRYPTED_SCHEMES = ("tls", "wss")
"""The Dask address schemes whose traffic is TLS."""
LOCAL_SCHEMES = ("inproc",)
"""The Dask address schemes that never leave the process."""


@dataclasses.dataclass(frozen=True)
class TlsFiles:
    """A client's TLS certificate files, PEM (the options of `dask scheduler` and `dask worker`)."""

    ca_file: Path
    """The certificate authority's certificate, which the scheduler's certificate must be signed by."""
    cert: Path
    """The client's certificate, signed by a certificate authority the scheduler trusts."""
    key: Path | None = None
    """The client's private key (None: it is in `cert`, after the certificate)."""

    def security(self) -> Security:
        """The Security of a client with these files, encryption required.

        Raises:
            ConfigError: a file that does not exist, named by its option.
        """
        for option, path in (("--tls-ca-file", self.ca_file), ("--tls-cert", self.cert), ("--tls-key", self.key)):
            if path is not None and not Path(path).is_file():
                raise ConfigError(f"{option} = {str(path)!r} is invalid: no such file")
        return Security(require_encryption=True, tls_ca_file=str(self.ca_file), tls_client_cert=str(self.cert),
                        tls_client_key=None if self.key is None else str(self.key))


def is_loopback_address(address: str) -> bool:
    """Whether the Dask `address` (``tcp://127.0.0.1:8786``, ``localhost:8786``, ``tls://[::1]:8786``, ...) is
    on this machine, from its text alone (module docstring).

    Raises:
        ConfigError: an address that does not parse.
    """
    scheme, location = _parse(address)
    if scheme in LOCAL_SCHEMES:
        return True
    try:
        host, _ = parse_host_port(location, default_port=8786)  # (the port does not matter here)
    except ValueError as e:
        raise ConfigError(f"--scheduler = {address!r} is invalid: {e}") from None
    if host.lower() == "localhost":
        return True
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:  # a host name: which machine it names is DNS's to say
        return False
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return ip.is_loopback


def _parse(address: str) -> tuple[str, str]:
    try:
        return parse_address(address)
    except ValueError as e:
        raise ConfigError(f"--scheduler = {address!r} is invalid: {e}") from None


def scheduler_security(address: str, tls_files: TlsFiles | None = None, insecure: bool = False) -> Security:
    """The Security with which to reach the scheduler at `address`, decided before any connection (module
    docstring): `tls_files`' certificates, or Dask's configuration's.

    Raises:
        ConfigError: a ``tls://`` address without a certificate; certificates for an address that is not
            ``tls://``; a plain address of another machine without `insecure`.
    """
    scheme, _ = _parse(address)
    security = tls_files.security() if tls_files is not None else Security()
    if scheme in ENCRYPTED_SCHEMES:
        if not (security.tls_ca_file and security.tls_client_cert):
            raise ConfigError(f"--scheduler = {address!r} needs a certificate: give --tls-ca-file and --tls-cert "
                              "(and --tls-key), or set distributed.comm.tls.ca-file and "
                              "distributed.comm.tls.client.cert in Dask's configuration")
        return security
    if tls_files is not None:
        raise ConfigError(f"--scheduler = {address!r} is invalid with certificates: they need a tls:// address")
    if not (insecure or is_loopback_address(address)):
        raise ConfigError(f"--scheduler = {address!r} is refused: it is not on this machine, and {scheme}:// is "
                          "neither encrypted nor authenticated (anyone who reaches the scheduler can run code on its "
                          "workers); use a tls:// address with certificates, or say --insecure")
    return security


@contextlib.contextmanager
def campaign_client(scheduler: str | None = None, workers: int | None = None, tls: bool = False,
                    tls_files: TlsFiles | None = None, insecure: bool = False):
    """A Dask client (module docstring): of the scheduler at `scheduler` (`scheduler_security`'s rule), or of a
    LocalCluster on this machine with `workers` worker processes (default: one per core) of one thread each,
    with a temporary certificate if `tls`. Closed (with the cluster) on exit.

    Raises:
        ConfigError: `scheduler_security`'s, before any connection; `tls` with a `scheduler`, or `tls_files`
            without one.
    """
    if scheduler is not None:
        if tls:
            raise ConfigError("--tls makes a temporary certificate for a local cluster, which a running scheduler "
                              "does not know: give its certificates (--tls-ca-file, --tls-cert, --tls-key)")
        with Client(scheduler, security=scheduler_security(scheduler, tls_files, insecure)) as client:
            yield client
        return
    if tls_files is not None:
        raise ConfigError("--tls-ca-file, --tls-cert and --tls-key are a running scheduler's (--scheduler); "
                          "a local cluster takes --tls")
    with LocalCluster(n_workers=workers or os.cpu_count(), threads_per_worker=1, processes=True,
                      dashboard_address=None, security=Security.temporary() if tls else None) as cluster, \
            Client(cluster) as client:
        yield client

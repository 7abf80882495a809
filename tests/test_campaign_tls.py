"""Who may join a campaign's cluster (aerobat_drake/studies/cluster.py): a plain scheduler address of another
machine refused from its text before any connection (the test lets no socket leave the loopback and no name be
looked up); a local cluster with a temporary certificate; and a TLS scheduler and worker started as
`dask scheduler` and `dask worker` processes with certificates made here, which fly two flights of
aerobat-campaign and refuse a client without the certificate."""

import datetime
import ipaddress
import json
import socket
import ssl
import subprocess
import sys
import time
from pathlib import Path

import dask
import pytest
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID
from distributed import Client
from distributed.security import Security

import aerobat_drake.studies.cluster as cluster_module
from aerobat_drake.config import ConfigError
from aerobat_drake.studies.cluster import TlsFiles, campaign_client, is_loopback_address, scheduler_security
from aerobat_drake_scripts import campaign as campaign_script

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "campaigns" / "smoke.yaml"


@pytest.fixture
def loopback_only(monkeypatch):
    """Fails the test on a connection to another machine or a name looked up (DNS)."""
    connect = socket.socket.connect

    def guarded_connect(sock, address):
        if sock.family in (socket.AF_INET, socket.AF_INET6) and not ipaddress.ip_address(address[0]).is_loopback:
            raise AssertionError(f"a connection to {address} left the machine")
        return connect(sock, address)

    def no_lookup(host, *args, **kwargs):
        raise AssertionError(f"{host!r} was looked up")

    monkeypatch.setattr(socket.socket, "connect", guarded_connect)
    for name in ("getaddrinfo", "gethostbyname", "gethostbyname_ex"):
        monkeypatch.setattr(socket, name, no_lookup)


@pytest.mark.parametrize("address, local", [
    ("tcp://127.0.0.1:8786", True), ("127.0.0.1:8786", True), ("tcp://127.8.9.10:8786", True),
    ("localhost:8786", True), ("tcp://LocalHost:8786", True), ("tcp://[::1]:8786", True),
    ("tcp://[::ffff:127.0.0.1]:8786", True), ("inproc://10.1.2.3/123/1", True),
    ("tcp://10.1.2.3:8786", False), ("tcp://192.168.0.7", False), ("tcp://[2001:db8::1]:8786", False),
    ("tcp://0.0.0.0:8786", False), ("tcp://scheduler.example.org:8786", False), ("tcp://localhost.:8786", False),
    ("tcp://my-laptop:8786", False),
])
def test_an_address_is_local_from_its_text_alone(loopback_only, address, local):
    assert is_loopback_address(address) is local


@pytest.mark.parametrize("address", ["tcp://10.1.2.3:8786", "scheduler.example.org:8786", "tcp://[2001:db8::1]:8786",
                                     "ws://10.1.2.3:8786"])
def test_a_plain_scheduler_on_another_machine_is_refused_unless_insecure(loopback_only, address):
    with pytest.raises(ConfigError, match="is refused: it is not on this machine.*--insecure"):
        scheduler_security(address)
    assert not scheduler_security(address, insecure=True).require_encryption
    assert not scheduler_security("tcp://127.0.0.1:8786").require_encryption  # the loopback is accepted


def test_tls_addresses_need_a_certificate_and_certificates_need_a_tls_address(loopback_only, tmp_path):
    with pytest.raises(ConfigError, match="needs a certificate: give --tls-ca-file and --tls-cert"):
        scheduler_security("tls://10.1.2.3:8786")
    files = write_certificates(tmp_path, "campaign")
    security = scheduler_security("tls://10.1.2.3:8786", files)
    assert security.require_encryption and security.tls_client_cert == str(files.cert)
    with pytest.raises(ConfigError, match="they need a tls:// address"):
        scheduler_security("tcp://127.0.0.1:8786", files)
    with pytest.raises(ConfigError, match=r"--tls-key = '.*nowhere.pem' is invalid: no such file"):
        scheduler_security("tls://10.1.2.3:8786", TlsFiles(files.ca_file, files.cert, tmp_path / "nowhere.pem"))


def test_dasks_own_tls_configuration_reaches_a_tls_scheduler(loopback_only, tmp_path):
    files = write_certificates(tmp_path, "campaign")
    with dask.config.set({"distributed.comm.tls.ca-file": str(files.ca_file),
                          "distributed.comm.tls.client.cert": str(files.cert),
                          "distributed.comm.tls.client.key": str(files.key)}):
        security = scheduler_security("tls://10.1.2.3:8786")
    assert (security.tls_ca_file, security.tls_client_key) == (str(files.ca_file), str(files.key))


def test_aerobat_campaign_refuses_a_plain_remote_scheduler_before_any_connection(loopback_only, monkeypatch,
                                                                               tmp_path, capsys):
    def no_client(*args, **kwargs):
        raise AssertionError("a client was made")

    monkeypatch.setattr(cluster_module, "Client", no_client)
    out = tmp_path / "out"
    status = run_main(["--campaign", str(SMOKE), "--out", str(out), "--scheduler", "tcp://10.1.2.3:8786"])
    assert status == 2
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert "error: --scheduler = 'tcp://10.1.2.3:8786' is refused: it is not on this machine" in error
    assert not out.exists()
    assert run_main(["--campaign", str(SMOKE), "--out", str(out), "--scheduler", "tcp://10.1.2.3:8786", "--tls"]) == 2
    assert "--tls makes a temporary certificate for a local cluster" in capsys.readouterr().err


def run_main(argv) -> int:
    try:
        campaign_script.main(argv)
    except SystemExit as e:
        return e.code
    return 0


def test_a_local_cluster_with_tls_admits_only_its_own_certificate():
    with campaign_client(workers=1, tls=True) as client:
        address = client.scheduler.address
        assert address.startswith("tls://127.0.0.1:")
        assert client.submit(sum, [1, 2], pure=False).result() == 3
        with pytest.raises(OSError):  # another certificate: the handshake fails, the client times out
            Client(address, security=Security.temporary(), timeout=3)


def write_certificates(folder: Path, name: str) -> TlsFiles:
    """A certificate authority and a certificate it signs for `name` (for every role: scheduler, worker and
    client, as Dask's own tests do), in PEM files in `folder`."""
    now = datetime.datetime.now(datetime.timezone.utc)

    def certificate(subject, key, issuer, issuer_key, ca):
        builder = (x509.CertificateBuilder().subject_name(subject).issuer_name(issuer).public_key(key.public_key())
                   .serial_number(x509.random_serial_number())
                   .not_valid_before(now - datetime.timedelta(hours=1)).not_valid_after(now + datetime.timedelta(days=1))
                   .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True)
                   .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
                   .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(issuer_key.public_key()),
                                  critical=False))
        if not ca:
            builder = builder.add_extension(x509.SubjectAlternativeName(
                [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]), critical=False)
        return builder.sign(issuer_key, hashes.SHA256())

    ca_key, key = ec.generate_private_key(ec.SECP256R1()), ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"{name} CA")])
    ca = certificate(ca_name, ca_key, ca_name, ca_key, ca=True)
    cert = certificate(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]), key, ca_name, ca_key, ca=False)
    files = TlsFiles(folder / f"{name}-ca.pem", folder / f"{name}-cert.pem", folder / f"{name}-key.pem")
    files.ca_file.write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    files.cert.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    files.key.write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                            serialization.NoEncryption()))
    return files


def tls_options(files: TlsFiles) -> list[str]:
    return ["--tls-ca-file", str(files.ca_file), "--tls-cert", str(files.cert), "--tls-key", str(files.key)]


@pytest.fixture
def tls_cluster(tmp_path):
    """A `dask scheduler` on tls://127.0.0.1 and one `dask worker` (one thread), both with the certificates of
    `write_certificates`; yields (its address, the files). Both processes are stopped at the end."""
    files = write_certificates(tmp_path, "campaign")
    scheduler_file = tmp_path / "scheduler.json"
    with open(tmp_path / "scheduler.log", "w") as scheduler_log, open(tmp_path / "worker.log", "w") as worker_log:
        processes = []
        try:
            processes.append(subprocess.Popen(
                [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0", "--protocol", "tls",
                 *tls_options(files), "--no-dashboard", "--scheduler-file", str(scheduler_file)],
                stdout=subprocess.DEVNULL, stderr=scheduler_log))
            deadline = time.monotonic() + 60
            while not scheduler_file.exists():
                assert processes[0].poll() is None and time.monotonic() < deadline, \
                    (tmp_path / "scheduler.log").read_text()
                time.sleep(0.1)
            address = json.loads(scheduler_file.read_text())["address"]
            processes.append(subprocess.Popen(
                [sys.executable, "-m", "dask", "worker", address, "--nthreads", "1", "--host", "127.0.0.1",
                 "--no-dashboard", *tls_options(files)],
                stdout=subprocess.DEVNULL, stderr=worker_log))
            yield address, files
        finally:
            for process in reversed(processes):
                process.terminate()
                try:
                    process.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()


def test_a_tls_scheduler_and_worker_fly_a_campaign_and_refuse_a_client_without_the_certificate(tls_cluster, tmp_path,
                                                                                              capsys):
    address, files = tls_cluster
    assert address.startswith("tls://127.0.0.1:")
    path = tmp_path / "two_flights.yaml"
    path.write_text(f"""
base_scenario: {ROOT / 'scenarios' / 'banking_turn.yaml'}
duration: 0.05
fidelity: fast
variations:
  cases:
    - {{}}
    - {{initial.position: [0.0, 0.0, 1.0]}}
""")
    out = tmp_path / "out"
    assert run_main(["--campaign", str(path), "--out", str(out), "--scheduler", address, *tls_options(files)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["flights"], summary["finished"], summary["errors"], summary["diverged"]) == (2, 2, 0, 0)
    for record in map(json.loads, map(Path.read_text, (out / "flights").glob("*.json"))):
        assert record["status"] == "ok" and record["metrics"]["duration_s"] == pytest.approx(0.05)

    # Without a certificate: aerobat-campaign stops before connecting, ...
    assert run_main(["--campaign", str(path), "--out", str(tmp_path / "refused"), "--scheduler", address]) == 2
    assert "needs a certificate" in capsys.readouterr().err
    # ... a Dask client with a certificate of another authority is not let in, ...
    with pytest.raises(OSError):
        Client(address, security=Security.temporary(), timeout=3)
    # ... and the scheduler ends a TLS handshake that brings no certificate.
    host, port = address.removeprefix("tls://").rsplit(":", 1)
    context = ssl.create_default_context(cafile=str(files.ca_file))
    context.check_hostname = False
    with socket.create_connection((host, int(port)), timeout=10) as raw:
        with pytest.raises(ssl.SSLError, match="CERTIFICATE_REQUIRED|certificate required"):
            with context.wrap_socket(raw) as tls:
                tls.recv(1)
    # The certificate's holder is still let in.
    with Client(address, security=files.security(), timeout=30) as client:
        assert client.submit(sum, [1, 2], pure=False).result() == 3

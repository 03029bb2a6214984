"""`tools.sim.fleet.free_ports`: listen ports a peer's outgoing connection cannot take."""

from __future__ import annotations

import socket

import pytest

from tools.sim.fleet import LISTEN_PORT_FLOOR, ephemeral_ports, free_ports


def test_free_ports_are_distinct_bindable_and_below_the_ephemeral_range() -> None:
    first, last = ephemeral_ports()
    assert 0 < first <= last
    ports = free_ports(32)
    assert len(set(ports)) == 32
    assert all(LISTEN_PORT_FLOOR <= port < first for port in ports)
    for port in ports:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as listener:
            listener.bind(("127.0.0.1", port))


def test_an_outgoing_connection_never_lands_on_a_picked_port() -> None:
    """The race it closes: a dial's local port is one of the ephemeral range, so it can
    never be one of ours, however many connections are opened meanwhile."""
    ports = set(free_ports(8))
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as server:
        server.bind(("127.0.0.1", 0))
        server.listen(64)
        clients = []
        try:
            for _ in range(50):
                client = socket.create_connection(server.getsockname())
                clients.append(client)
                assert client.getsockname()[1] not in ports
        finally:
            for client in clients:
                client.close()


def two_free_ports_in_a_row() -> int:
    """A port p with p and p + 1 both free."""
    for port in free_ports(50):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
            try:
                probe.bind(("127.0.0.1", port + 1))
            except OSError:
                continue
        return port
    raise AssertionError("no two free ports in a row")


def test_a_port_someone_listens_on_is_never_handed_out(monkeypatch: pytest.MonkeyPatch) -> None:
    port = two_free_ports_in_a_row()
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as taken:
        taken.bind(("127.0.0.1", port))
        taken.listen(1)
        # A range of two ports, one of them taken: the other one, every time.
        monkeypatch.setattr("tools.sim.fleet.LISTEN_PORT_FLOOR", port)
        monkeypatch.setattr("tools.sim.fleet.ephemeral_ports", lambda: (port + 2, 60999))
        for _ in range(20):
            assert free_ports(1) == [port + 1]


def test_more_ports_than_the_range_holds_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="listen ports"):
        free_ports(10**6)
    with pytest.raises(ValueError, match="listen ports"):
        free_ports(2**63)
    with pytest.raises(ValueError, match="listen ports"):
        free_ports(-1)

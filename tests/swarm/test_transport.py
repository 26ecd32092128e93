"""Listening ports: picked below the kernel's ephemeral range, where no outgoing connection can
take one between the pick and the listen."""

from __future__ import annotations

import socket

import pytest

from swarm import transport


def test_listening_ports_are_picked_below_the_ephemeral_range() -> None:
    low = transport._ephemeral_low()
    ports = {int(transport.free_tcp_locator().rsplit(":", 1)[1]) for _ in range(20)}
    assert all(transport.LISTEN_PORT_LOW <= p < low for p in ports) and len(ports) > 1
    for p in ports:  # each was free when picked, and is still bindable now
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("127.0.0.1", p))


def test_without_room_below_the_range_port_zero_resolution_is_used(monkeypatch: pytest.MonkeyPatch) -> None:
    kernel_low = transport._ephemeral_low()
    monkeypatch.setattr(transport, "_ephemeral_low", lambda: transport.LISTEN_PORT_LOW)
    port = int(transport.free_tcp_locator().rsplit(":", 1)[1])
    assert port >= kernel_low  # the kernel's pick: inside its ephemeral range

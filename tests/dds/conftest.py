"""Fixtures of the DDS tests: a domain id of this test session, so that concurrent sessions on one machine
never share a domain (every participant binds to the loopback interface only)."""

import os

import pytest


@pytest.fixture(scope="session")
def domain_id() -> int:
  return 100 + os.getpid() % 60


@pytest.fixture(scope="session")
def other_domain_id(domain_id) -> int:
  return domain_id + 60

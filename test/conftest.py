"""Shared test settings: hypothesis profiles sized for CI on 2 cores."""

import os


# ROS tests talk over loopback only, on a domain of their own.
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(20 + os.getpid() % 80))

from hypothesis import HealthCheck, settings  # noqa: E402 - after the ROS environment


settings.register_profile(
    'ci',
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)
settings.register_profile(
    'dev', max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile(os.environ.get('HYPOTHESIS_PROFILE', 'ci'))

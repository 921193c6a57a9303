# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
SROS2: a talker/listener pair under ``ROS_SECURITY_STRATEGY=Enforce`` with a keystore made here.

The keystore is what ``ros2 security create_keystore`` / ``create_enclave`` would lay out (one CA for
identities and permissions, an EC P-256 identity per enclave, governance and permissions signed as S/MIME),
made with the ``openssl`` command because the PyPI wheels ship no ``sros2``. Where the middleware has DDS
security, the secured pair must talk and a listener without an enclave must hear nothing. Where it has
none (the PyPI ``rmw_fastrtps_cpp`` / Fast DDS 2.14 wheels, built without ``-DSECURITY=ON``), the test
checks that the secured process refuses to start (no silent fall-back to clear text) and skips, quoting
the middleware's error.
"""

import os
from pathlib import Path
import shutil
import subprocess
import sys
import textwrap

import pytest

pytest.importorskip('rclpy')

from conftest import DOMAIN_ID  # noqa: E402

pytestmark = [pytest.mark.ros]

NO_SECURITY = "This Fast DDS version doesn't have the security libraries"
ENCLAVES = ('/dynarray/talker', '/dynarray/listener')

GOVERNANCE = """<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains><id_range><min>0</min><max>232</max></id_range></domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>SIGN</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
"""

PERMISSIONS = """<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="{name}">
      <subject_name>CN={cn}</subject_name>
      <validity><not_before>2020-01-01T00:00:00</not_before><not_after>2099-01-01T00:00:00</not_after></validity>
      <allow_rule>
        <domains><id>{domain}</id></domains>
        <publish><topics><topic>*</topic></topics></publish>
        <subscribe><topics><topic>*</topic></topics></subscribe>
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
"""

NODE = textwrap.dedent('''
    import sys, time
    import rclpy
    from std_msgs.msg import String
    role = sys.argv[1]
    rclpy.init(args=sys.argv)
    node = rclpy.create_node('sros2_' + role)
    got = []
    if role == 'talker':
        pub = node.create_publisher(String, 'chatter', 10)
        node.create_timer(0.1, lambda: pub.publish(String(data='secret')))
    else:
        node.create_subscription(String, 'chatter', lambda m: got.append(m.data), 10)
    end = time.monotonic() + float(sys.argv[2])
    while time.monotonic() < end and not got:
        rclpy.spin_once(node, timeout_sec=0.1)
    print('received' if got else 'nothing', flush=True)
    rclpy.shutdown()
''')


def _openssl(*args, cwd):
    subprocess.run(['openssl', *args], cwd=cwd, check=True, capture_output=True)


def make_keystore(root, enclaves, domain_id):
    """Lay out ``root/enclaves/<enclave>/`` with the six files rmw security expects; return ``root``."""
    root = Path(root)
    ca = root / 'ca'
    ca.mkdir(parents=True)
    _openssl('req', '-x509', '-newkey', 'ec', '-pkeyopt', 'ec_paramgen_curve:prime256v1', '-nodes',
             '-keyout', 'ca.key.pem', '-out', 'ca.cert.pem', '-days', '3650', '-subj', '/CN=dynarray_test_ca',
             cwd=ca)
    (ca / 'governance.xml').write_text(GOVERNANCE)
    _openssl('smime', '-sign', '-text', '-in', 'governance.xml', '-out', 'governance.p7s',
             '-signer', 'ca.cert.pem', '-inkey', 'ca.key.pem', cwd=ca)
    for enclave in enclaves:
        d = root / 'enclaves' / enclave.strip('/')
        d.mkdir(parents=True)
        cn = enclave.strip('/').replace('/', '_')
        _openssl('req', '-new', '-newkey', 'ec', '-pkeyopt', 'ec_paramgen_curve:prime256v1', '-nodes',
                 '-keyout', 'key.pem', '-out', 'req.csr', '-subj', f'/CN={cn}', cwd=d)
        _openssl('x509', '-req', '-in', 'req.csr', '-CA', str(ca / 'ca.cert.pem'), '-CAkey',
                 str(ca / 'ca.key.pem'), '-CAcreateserial', '-out', 'cert.pem', '-days', '3650', cwd=d)
        (d / 'permissions.xml').write_text(PERMISSIONS.format(name=enclave, cn=cn, domain=domain_id))
        _openssl('smime', '-sign', '-text', '-in', 'permissions.xml', '-out', 'permissions.p7s',
                 '-signer', str(ca / 'ca.cert.pem'), '-inkey', str(ca / 'ca.key.pem'), cwd=d)
        for name in ('identity_ca.cert.pem', 'permissions_ca.cert.pem'):
            shutil.copy(ca / 'ca.cert.pem', d / name)
        shutil.copy(ca / 'governance.p7s', d / 'governance.p7s')
    return root


def _start(script, role, seconds, env, enclave=None):
    argv = [sys.executable, str(script), role, str(seconds), '--ros-args']
    if enclave:
        argv += ['--enclave', enclave]
    return subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def test_secured_pair_talks_and_an_unauthenticated_listener_hears_nothing(ros_env, tmp_path):
    if shutil.which('openssl') is None:
        pytest.skip('no openssl command to make the keystore with')
    keystore = make_keystore(tmp_path / 'keystore', ENCLAVES, DOMAIN_ID)
    script = tmp_path / 'sros2_node.py'
    script.write_text(NODE)
    secure = dict(ros_env, ROS_SECURITY_KEYSTORE=str(keystore), ROS_SECURITY_ENABLE='true',
                  ROS_SECURITY_STRATEGY='Enforce')
    probe = _start(script, 'listener', 0.5, secure, ENCLAVES[1])
    out, _ = probe.communicate(timeout=60)
    if NO_SECURITY in out:
        # refused, not run in clear text: the process failed and said why
        assert probe.returncode != 0 and 'received' not in out and 'nothing' not in out, out
        line = next(ln for ln in out.splitlines() if NO_SECURITY in ln)
        pytest.skip(f'the middleware has no DDS security plugins; with ROS_SECURITY_STRATEGY=Enforce and a '
                    f'complete keystore creating a node fails: {line.strip()}')
    assert probe.returncode == 0, out
    plain = {k: v for k, v in ros_env.items() if not k.startswith('ROS_SECURITY')}
    talker = _start(script, 'talker', 25.0, secure, ENCLAVES[0])
    try:
        listener = _start(script, 'listener', 20.0, secure, ENCLAVES[1])
        outsider = _start(script, 'listener', 10.0, plain)
        heard, _ = listener.communicate(timeout=60)
        eavesdropped, _ = outsider.communicate(timeout=60)
    finally:
        talker.kill()
        talker.communicate(timeout=10)
    assert 'received' in heard, heard
    assert 'nothing' in eavesdropped and 'received' not in eavesdropped, eavesdropped


def test_enforce_without_keystore_refuses_to_start(ros_env, tmp_path):
    script = tmp_path / 'sros2_node.py'
    script.write_text(NODE)
    env = dict(ros_env, ROS_SECURITY_KEYSTORE=str(tmp_path / 'missing'), ROS_SECURITY_ENABLE='true',
               ROS_SECURITY_STRATEGY='Enforce')
    p = _start(script, 'listener', 0.5, env, ENCLAVES[1])
    out, _ = p.communicate(timeout=60)
    assert p.returncode != 0 and 'nothing' not in out, out
    assert 'SECURITY ERROR' in out or 'does not exist' in out, out
    assert os.path.exists(tmp_path / 'missing') is False

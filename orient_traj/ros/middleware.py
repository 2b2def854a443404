"""
The Fast DDS profile the node gives itself, so that opening its shared memory stalls no one.

Fast DDS (the Jazzy default middleware) opens another participant's shared-memory port
when it first sends to it, and checks the port's listener first. If the listener has
been idle since the last check, the opener sleeps a third of the port's health-check
time, 333 ms by default, while it holds its participant's send lock, so every publish
of that process waits too, and so do its subscribers' acknowledgements, which holds up
their delivery (here: after about one participant in two that joined;
eProsima/Fast-DDS#6535). The length of the sleep is set by whoever created the port.
The node's profile, `PROFILE`, is Fast DDS's own transports with a 150 ms check: its
ports, and those of its ~/plan helper, which starts with it, cost whoever opens them
50 ms (150 ms at most, when the listener is slow to wake). `use_profile` gives it to
the node's process when the user has not chosen a profile of their own.

"""
import os
import xml.etree.ElementTree as ElementTree

#: orient_traj's Fast DDS profile (XML).
PROFILE = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'fastdds.xml')
#: Where Fast DDS 2 (Jazzy) looks for a profile, and where Fast DDS 3 does.
VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
#: The profile Fast DDS reads from the working directory as well, unless told to skip it.
WORKING_DIRECTORY_PROFILE = 'DEFAULT_FASTRTPS_PROFILES.xml'
FAST_DDS = ('rmw_fastrtps_cpp', 'rmw_fastrtps_dynamic_cpp')
_NAMESPACE = '{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}'


def health_check_ms(path=PROFILE):
    """Return the shared-memory health-check time of the profile at `path`, in ms."""
    found = ElementTree.parse(path).getroot().find(
        f'.//{_NAMESPACE}transport_descriptor[{_NAMESPACE}type="SHM"]'
        f'/{_NAMESPACE}healthy_check_timeout_ms')
    return int(found.text)


_USED = (f'middleware: Fast DDS profile {PROFILE} (shared-memory ports health-checked in '
         f'{health_check_ms()} ms, not 1000 ms)')


def use_profile(environ=None, cwd=None):
    """
    Point Fast DDS at `PROFILE` unless the user chose another profile or middleware.

    Call it before ``rclpy.init``: Fast DDS reads its profile once per process, and child
    processes started afterwards inherit the choice.

    Parameters
    ----------
    environ : mapping, optional
        The environment to read and change; default `os.environ`.
    cwd : str, optional
        The working directory Fast DDS will look in; default the current one.

    Returns
    -------
    str or None
        The line to log: which profile the node uses and why; None under a middleware
        other than Fast DDS.

    """
    environ = os.environ if environ is None else environ
    rmw = environ.get('RMW_IMPLEMENTATION', '') or FAST_DDS[0]
    if rmw not in FAST_DDS:
        return None
    for variable in VARIABLES:
        if variable in environ:
            if os.path.realpath(environ[variable]) == os.path.realpath(PROFILE):
                return _USED
            if not os.path.isfile(environ[variable]):
                return (f'middleware: {variable} names no file ({environ[variable]!r}), so '
                        "Fast DDS runs on its defaults, not on orient_traj's profile")
            return (f'middleware: {variable} is set ({environ[variable]!r}), so Fast DDS '
                    "uses that profile, not orient_traj's")
    here = os.getcwd() if cwd is None else cwd
    if (environ.get('SKIP_DEFAULT_XML_FILE', '')[:1] != '1'
            and os.path.exists(os.path.join(here, WORKING_DIRECTORY_PROFILE))):
        return (f'middleware: Fast DDS uses {WORKING_DIRECTORY_PROFILE} from {here}, not '
                "orient_traj's profile")
    environ[VARIABLES[0]] = PROFILE
    return _USED

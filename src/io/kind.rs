//! The kinds of file a user may pass as a scan by mistake, or hope pantilt reads, told by their
//! first bytes before they are read as text or raw records: a ROS bag read as text would fail
//! at "byte 0xea at column 58 is not text", which says nothing of what to do.

/// A kind of file that is not a scan pantilt reads: what it is, and what to do instead.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct FileKind {
    /// What the file is (`a ROS 1 bag`).
    pub(crate) kind: &'static str,
    /// What to do with it.
    pub(crate) advice: &'static str,
}

/// The kinds known, each by its leading bytes (the formats' own magic numbers).
const KINDS: [(&[u8], FileKind); 16] = [
    (
        b"#ROSBAG V",
        FileKind {
            kind: "a ROS 1 bag",
            advice: "export its LaserScan and joint messages to CSV (rosbag's Python API or \
                     `rostopic echo -b BAG -p TOPIC`) and convert that",
        },
    ),
    (
        b"\x89MCAP0\r\n",
        FileKind {
            kind: "an MCAP file",
            advice: "pantilt reads a ROS 2 recording of LaserScan and JointState from a file \
                     or bag folder by its name, not from standard input",
        },
    ),
    (
        b"\xd4\xc3\xb2\xa1",
        FileKind {
            kind: "a packet capture (pcap)",
            advice: "extract the lidar's samples from the packets to CSV or raw records",
        },
    ),
    (
        b"\xa1\xb2\xc3\xd4",
        FileKind {
            kind: "a packet capture (pcap)",
            advice: "extract the lidar's samples from the packets to CSV or raw records",
        },
    ),
    (
        b"\x4d\x3c\xb2\xa1",
        FileKind {
            kind: "a packet capture (pcap)",
            advice: "extract the lidar's samples from the packets to CSV or raw records",
        },
    ),
    (
        b"\x0a\x0d\x0d\x0a",
        FileKind {
            kind: "a packet capture (pcapng)",
            advice: "extract the lidar's samples from the packets to CSV or raw records",
        },
    ),
    (
        b"LASF",
        FileKind {
            kind: "a LAS or LAZ point cloud",
            advice: "it holds points already, not pan/tilt samples: open it in a viewer",
        },
    ),
    (
        b"ply\n",
        FileKind {
            kind: "a PLY point cloud",
            advice: "it holds points already, not pan/tilt samples: open it in a viewer",
        },
    ),
    (
        b"ply\r\n",
        FileKind {
            kind: "a PLY point cloud",
            advice: "it holds points already, not pan/tilt samples: open it in a viewer",
        },
    ),
    (
        b"# .PCD",
        FileKind {
            kind: "a PCD point cloud",
            advice: "it holds points already, not pan/tilt samples: open it in a viewer",
        },
    ),
    (
        b"ASTM-E57",
        FileKind {
            kind: "an E57 file",
            advice: "it holds points already, not pan/tilt samples: open it in a viewer",
        },
    ),
    (
        b"\x93NUMPY",
        FileKind {
            kind: "a NumPy .npy array",
            advice: "pass the array to pantilt's Python package (pantilt.transform), or save it \
                     with numpy's tofile() as raw records (--layout)",
        },
    ),
    (
        b"\x1f\x8b",
        FileKind {
            kind: "gzip-compressed",
            advice: "decompress it first (gunzip -k FILE), or pipe it: gunzip -c FILE | pantilt \
                     convert - ...",
        },
    ),
    (
        b"PK\x03\x04",
        FileKind {
            kind: "a zip archive",
            advice: "unpack it first and convert the scan inside",
        },
    ),
    (
        b"\x28\xb5\x2f\xfd",
        FileKind {
            kind: "zstd-compressed",
            advice: "decompress it first (zstd -d FILE), or pipe it: zstd -dc FILE | pantilt \
                     convert - ...",
        },
    ),
    (
        b"BZh",
        FileKind {
            kind: "bzip2-compressed",
            advice: "decompress it first (bunzip2 -k FILE), or pipe it: bzip2 -dc FILE | \
                     pantilt convert - ...",
        },
    ),
];

/// The kind of file whose first bytes are `head`, where it is one pantilt does not read as a
/// scan. A text scan starts with digits, a header or a banner, none of which begins like these
/// (`ply` and `BZh` only as whole leading words no header has).
pub(crate) fn sniff(head: &[u8]) -> Option<FileKind> {
    KINDS
        .iter()
        .find(|(magic, _)| head.starts_with(magic))
        .map(|&(_, kind)| kind)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn magic_numbers_and_scans() {
        let is = |head: &[u8]| sniff(head).map(|k| k.kind);
        assert_eq!(is(b"#ROSBAG V2.0\n\xea\x00"), Some("a ROS 1 bag"));
        assert_eq!(is(b"\x89MCAP0\r\n\x01"), Some("an MCAP file"));
        assert_eq!(is(b"LASF\x00\x00"), Some("a LAS or LAZ point cloud"));
        assert_eq!(is(b"ply\nformat ascii 1.0\n"), Some("a PLY point cloud"));
        assert_eq!(is(b"\x93NUMPY\x01\x00"), Some("a NumPy .npy array"));
        assert_eq!(is(b"\x1f\x8b\x08"), Some("gzip-compressed"));
        // Scans, and what begins like a kind only in part.
        for scan in [
            &b"distance,pan,tilt\n1,2,3\n"[..],
            b"1.5 0 0\n",
            b"# LIDAR-Lite scanner\npan,tilt,distance\n",
            b"\xef\xbb\xbfpan,tilt,distance\n",
            b"plywood,pan,tilt,distance\n",
            b"#ROS",
            b"",
        ] {
            assert_eq!(is(scan), None, "{:?}", String::from_utf8_lossy(scan));
        }
    }
}

//! Reading samples and writing points and images. Sources yield raw samples chunk by chunk
//! ([`source`]: [`raw`] records, [`text`] scans and serial logs); sinks take points chunk by
//! chunk ([`sink`]: [`ply`], [`pcd`], [`las`] and LAZ, [`copc`], [`xyz`], [`mcap`], [`e57`], [`split`] by a
//! column), through
//! the shared record encoders ([`encode`]); every file a run writes is checked and committed
//! by [`output`], so memory stays bounded whatever the file size, and a failed run leaves no
//! file. [`image`] encodes depth images, [`small_file`] reads rig and site files.

pub(crate) mod copc;
pub(crate) mod e57;
pub(crate) mod encode;
pub(crate) mod image;
pub(crate) mod kind;
pub(crate) mod las;
pub(crate) mod mcap;
pub(crate) mod output;
pub(crate) mod pcd;
pub(crate) mod ply;
pub(crate) mod raw;
pub(crate) mod ros2;
pub(crate) mod sink;
pub(crate) mod small_file;
pub(crate) mod source;
pub(crate) mod split;
pub(crate) mod text;
pub(crate) mod xyz;

//! The record transfer of a [`Node`] (protocol `can::transfer`): upload of the record, the
//! service mode that unlocks a download, the download itself, commit to flash and read-back.

use super::*;

impl<B: Can, F: NorFlash, P: ChainPort, K: Clock, J: JointIo, const N: usize> Node<B, F, P, K, J, N>
where
    B::Frame: FdFrame,
{
    pub(super) fn respond(&mut self, r: Response) {
        if let Some(a) = self.address {
            self.send(&Message::Response(a, r), false);
        }
    }

    pub(super) fn abort(&mut self, code: AbortCode) {
        self.upload = None;
        self.download = None;
        self.respond(Response::Abort { code });
    }

    pub(super) fn lock_service(&mut self) {
        self.service = false;
        self.challenge = None;
        self.download = None;
        self.staged = None;
    }

    pub(super) fn record_crc(&self) -> u32 {
        if self.record_len == 0 {
            0
        } else {
            transfer_crc(self.record_bytes())
        }
    }

    pub(super) fn on_request(&mut self, r: Request) {
        let bs_max = self.cfg.block_size.clamp(1, transfer::MAX_BLOCK_SIZE);
        match r {
            Request::UploadInit { block_size } => {
                if self.record_len == 0 {
                    return self.abort(AbortCode::LENGTH);
                }
                let bs = block_size.min(bs_max);
                self.upload = Some(Upload { base: 0, block_size: bs, sent: 0, next: 1 });
                self.respond(Response::UploadInitAck { len: self.record_len as u16, block_size: bs });
            }
            Request::BlockAck { ack_seq, block_size } => {
                let Some(mut u) = self.upload else { return self.abort(AbortCode::UNKNOWN_COMMAND) };
                if ack_seq > u.sent {
                    return self.abort(AbortCode::SEQUENCE);
                }
                u.base += ack_seq as usize;
                u.block_size = block_size.min(bs_max);
                let total = self.record_len.div_ceil(SEGMENT_DATA);
                if u.base >= total {
                    self.upload = None;
                    let crc = self.record_crc();
                    self.respond(Response::UploadEnd { crc });
                } else {
                    u.sent = (total - u.base).min(u.block_size as usize) as u8;
                    u.next = 1;
                    self.upload = Some(u);
                }
            }
            Request::DownloadInit { len, block_size } => {
                if !self.service {
                    return self.abort(AbortCode::READ_ONLY);
                }
                if self.nmt != NmtState::PreOperational {
                    return self.abort(AbortCode::STATE);
                }
                if len as usize > Self::record_capacity() {
                    return self.abort(AbortCode::OUT_OF_MEMORY);
                }
                if len == 0 {
                    return self.abort(AbortCode::LENGTH);
                }
                let bs = block_size.min(bs_max);
                self.staged = None;
                self.download =
                    Some(Download { len: len as usize, received: 0, block_size: bs, last_good: 0, done: false });
                self.respond(Response::DownloadInitAck { block_size: bs });
            }
            Request::DownloadEnd { crc } => {
                let Some(d) = self.download else { return self.abort(AbortCode::UNKNOWN_COMMAND) };
                if !d.done {
                    return self.abort(AbortCode::LENGTH);
                }
                let bytes = &self.stage.0[..d.len];
                if transfer_crc(bytes) != crc {
                    return self.abort(AbortCode::CRC);
                }
                match load_record(bytes) {
                    Ok(rec) if rec.identity.serial == self.serial => {}
                    _ => return self.abort(AbortCode::INVALID_RECORD),
                }
                self.download = None;
                self.staged = Some((d.len, crc));
                self.respond(Response::DownloadEndAck { crc });
            }
            Request::ServiceChallenge { op } => self.on_challenge_request(op),
            Request::ServiceUnlock { part, data } => self.on_answer(part, &data),
            Request::ServiceCommit { crc } => {
                if !self.service {
                    return self.abort(AbortCode::READ_ONLY);
                }
                if self.nmt != NmtState::PreOperational || self.under_torque() {
                    return self.abort(AbortCode::STATE);
                }
                let Some((len, staged_crc)) = self.staged else { return self.abort(AbortCode::STATE) };
                if crc != staged_crc {
                    return self.abort(AbortCode::CRC);
                }
                match self.commit(len) {
                    Ok(()) => {
                        self.staged = None;
                        let crc = self.record_crc();
                        self.respond(Response::ServiceAck { op: ServiceOp::Commit, revision: self.revision, crc });
                    }
                    Err(_) => self.abort(AbortCode::STORE),
                }
            }
            Request::ServiceLock => {
                self.lock_service();
                let crc = self.record_crc();
                self.respond(Response::ServiceAck { op: ServiceOp::Lock, revision: self.revision, crc });
            }
            Request::Abort { .. } => {
                self.upload = None;
                self.download = None;
            }
        }
    }

    /// A challenge request (protocol `can::transfer`, "Service mode"): refused while not allowed,
    /// without a module key, or during a back-off; otherwise the previous session ends, the next
    /// counter is written to flash and only then the nonce goes out in three frames.
    fn on_challenge_request(&mut self, op: AuthOp) {
        self.challenge = None;
        if !service_unlock_allowed(self.nmt, self.drive) || self.stop.is_some() {
            return self.abort(AbortCode::STATE);
        }
        if self.module_key.is_none() {
            return self.abort(AbortCode::NO_KEY);
        }
        let now = self.clock.now_us();
        if now < self.backoff_until_us {
            let s = (self.backoff_until_us - now).div_ceil(1_000_000);
            return self.abort(AbortCode::backoff(s.min(u32::MAX as u64) as u32));
        }
        self.lock_service();
        let counter = match self.store.next_nonce_counter(&mut self.stage.0) {
            Ok(c) => c,
            Err(StoreError::TooBig) => return self.abort(AbortCode::STATE),
            Err(StoreError::Flash) => return self.abort(AbortCode::STORE),
        };
        let nonce = Nonce::new(counter, &self.cfg.uid);
        self.challenge = Some(Challenge { nonce, op, got: 0, tag: [0; TAG_LEN] });
        for (part, data) in transfer::split_parts(&nonce.0).into_iter().enumerate() {
            self.respond(Response::Challenge { part: part as u8, data });
        }
    }

    /// Counts a failed answer and starts or extends the back-off.
    fn auth_failed(&mut self) {
        self.auth_failures = self.auth_failures.saturating_add(1);
        self.auth_fail_run = self.auth_fail_run.saturating_add(1);
        let s = transfer::backoff_s(self.auth_fail_run);
        if s > 0 {
            self.backoff_until_us = self.clock.now_us().saturating_add(s as u64 * 1_000_000);
        }
    }

    /// One answer frame. The third (in order) consumes the nonce and unlocks service mode iff the
    /// tag verifies (constant-time compare); an out-of-order part consumes it too.
    fn on_answer(&mut self, part: u8, data: &[u8; transfer::PART_BYTES]) {
        let Some(mut ch) = self.challenge.take() else {
            // One refusal (and one count) per answer: its first part. Later parts without a
            // challenge are the rest of an answer already refused (or consumed): dropped.
            if part == 0 {
                self.auth_failed();
                self.abort(AbortCode::NO_CHALLENGE);
            }
            return;
        };
        if part != ch.got {
            return self.abort(AbortCode::SEQUENCE);
        }
        transfer::join_part(&mut ch.tag, part, data);
        ch.got += 1;
        if ch.got < transfer::AUTH_PARTS {
            self.challenge = Some(ch);
            return;
        }
        if !service_unlock_allowed(self.nmt, self.drive) || self.stop.is_some() {
            return self.abort(AbortCode::STATE);
        }
        let Some(key) = self.module_key else { return self.abort(AbortCode::NO_KEY) };
        if !protocol::auth::verify_tag(&key, &ch.nonce, self.serial, ch.op, &ch.tag) {
            self.auth_failed();
            return self.abort(AbortCode::ACCESS);
        }
        self.auth_fail_run = 0;
        self.service = ch.op == AuthOp::RecordWrite;
        let crc = self.record_crc();
        self.respond(Response::ServiceAck { op: ServiceOp::Unlock, revision: self.revision, crc });
    }

    /// Writes the staged record to flash and reads it back into the record buffer; `Ok` only if
    /// the bytes read back equal the staged ones and pass [`load_record`].
    pub(super) fn commit(&mut self, len: usize) -> Result<(), StoreError> {
        self.upload = None;
        let written = self.store.write(Key::Record, &self.stage.0[..len], &mut self.record.0);
        // Whatever happened, the RAM copy is what the flash now holds.
        self.load_record_from_flash();
        written?;
        if self.record_bytes() != &self.stage.0[..len] || self.record_state != RecordState::Valid {
            return Err(StoreError::Flash);
        }
        Ok(())
    }

    pub(super) fn on_download_segment(&mut self, seg: &Segment) {
        let Some(mut d) = self.download else { return };
        if seg.seq == 0 || seg.seq > d.block_size {
            return self.abort(AbortCode::SEQUENCE);
        }
        if !d.done && seg.seq == d.last_good + 1 {
            let Some(bytes) = seg.record_bytes(d.received, d.len) else {
                return self.abort(AbortCode::LENGTH);
            };
            let end = d.received + bytes.len();
            self.stage.0[d.received..end].copy_from_slice(bytes);
            d.received = end;
            d.last_good = seg.seq;
            d.done = seg.last;
        }
        let ack = (seg.seq == d.block_size || seg.last).then_some(d.last_good);
        if ack.is_some() {
            d.last_good = 0;
        }
        self.download = Some(d);
        if let Some(ack_seq) = ack {
            self.respond(Response::BlockAck { ack_seq, block_size: d.block_size });
        }
    }

    /// Queues the segments of the current upload block while the transmit queue has room.
    pub(super) fn pump_upload(&mut self) {
        let Some(address) = self.address else { return };
        while let Some(mut u) = self.upload {
            if u.next > u.sent || self.tx.is_full() {
                return;
            }
            let i = u.base + u.next as usize - 1;
            let start = i * SEGMENT_DATA;
            let end = (start + SEGMENT_DATA).min(self.record_len);
            let Ok(data) = heapless::Vec::from_slice(&self.record.0[start..end]) else { return };
            let seg = Segment { seq: u.next, last: end == self.record_len, data };
            u.next += 1;
            self.upload = Some(u);
            self.send(&Message::UploadSegment(address, seg), false);
        }
    }
}

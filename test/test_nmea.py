"""NMEA 0183 heading sentences: checksum, framing, table-driven parsing, rejects counted."""

from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st
import pytest

from watercraft_control.core import nmea

# From the Honeywell HMR3000 manual.
HMR3000_VECTORS = [
    ('$HCHDG,85.8,0.0,E,0.0,E*77', 'HDG', 85.8, 0.0, 0.0),
    ('$HCHDG,271.1,10.7,E,12.2,W*52', 'HDG', 271.1, 10.7, -12.2),
    ('$HCHDT,86.2,T*15', 'HDT', 86.2, None, None),
    ('$HCHDT,0.9,T*20', 'HDT', 0.9, None, None),
]


@pytest.mark.parametrize('text, sid, heading, deviation, variation', HMR3000_VECTORS)
def test_manufacturer_vectors_parse_to_documented_headings(text, sid, heading, deviation,
                                                           variation):
    sentence = nmea.parse_sentence(text)
    assert sentence.talker == 'HC'
    assert sentence.sentence_id == sid
    assert sentence.heading_deg == pytest.approx(heading, abs=1e-9)
    assert sentence.deviation_deg == (None if deviation is None else pytest.approx(deviation))
    assert sentence.variation_deg == (None if variation is None else pytest.approx(variation))


@pytest.mark.parametrize('text', [v[0] for v in HMR3000_VECTORS])
def test_vector_checksums_are_the_xor_between_dollar_and_star(text):
    body, given_hex = text[1:].split('*')
    assert nmea.checksum(body) == int(given_hex, 16)
    assert nmea.format_sentence(body) == (text + '\r\n').encode('ascii')


def test_checksum_of_bytes_and_str_agree_and_empty_is_zero():
    assert nmea.checksum('HCHDT,86.2,T') == nmea.checksum(b'HCHDT,86.2,T') == 0x15
    assert nmea.checksum('') == 0


@pytest.mark.parametrize('talker', ['HC', 'HE', 'II', 'GP'])
@pytest.mark.parametrize('body, sid, heading', [
    ('{t}HDM,123.4,M', 'HDM', 123.4),
    ('{t}HDT,359.9,T', 'HDT', 359.9),
    ('{t}HDG,0.0,,,,', 'HDG', 0.0),
])
def test_any_talker_is_accepted(talker, body, sid, heading):
    sentence = nmea.parse_sentence(nmea.format_sentence(body.format(t=talker)).decode())
    assert (sentence.talker, sentence.sentence_id) == (talker, sid)
    assert sentence.heading_deg == pytest.approx(heading)


def test_kvh_short_hdg_form_means_not_programmed():
    sentence = nmea.parse_sentence(nmea.format_sentence('HCHDG,45.5,').decode())
    assert sentence.heading_deg == pytest.approx(45.5)
    assert sentence.deviation_deg is None and sentence.variation_deg is None


def test_empty_deviation_and_variation_fields_are_none():
    sentence = nmea.parse_sentence(nmea.format_sentence('HCHDG,10.0,,,3.5,E').decode())
    assert sentence.deviation_deg is None
    assert sentence.variation_deg == pytest.approx(3.5)


def test_trailing_line_end_and_lower_case_hex_are_tolerated():
    body = 'HCHDT,0.9,T'   # checksum 0x20 has no letters; use one that has
    assert nmea.parse_sentence(f'${body}*20\r\n').heading_deg == pytest.approx(0.9)
    body = 'HCHDM,10.0,M'
    lower = f'${body}*{nmea.checksum(body):02x}'
    assert nmea.parse_sentence(lower).heading_deg == pytest.approx(10.0)


@pytest.mark.parametrize('text, kind', [
    ('$HCHDT,86.2,T', nmea.MISSING_CHECKSUM),
    ('$HCHDT,86.2,T*16', nmea.BAD_CHECKSUM),
    ('$HCHDT,86.2,T*1', nmea.BAD_CHECKSUM),
    ('$HCHDT,86.2,T*', nmea.BAD_CHECKSUM),
    ('$HCHDT,86.2,T*15X', nmea.BAD_CHECKSUM),
    ('HCHDT,86.2,T*15', nmea.BAD_ADDRESS),
])
def test_malformed_checksums_are_rejected_by_kind(text, kind):
    with pytest.raises(nmea.NmeaError) as info:
        nmea.parse_sentence(text)
    assert info.value.kind == kind


@pytest.mark.parametrize('body, kind', [
    ('GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W', nmea.UNSUPPORTED),
    ('HCHDX,86.2,T', nmea.UNSUPPORTED),
    ('hchdt,86.2,T', nmea.BAD_ADDRESS),
    ('HCHD,86.2,T', nmea.BAD_ADDRESS),
    ('H1HDT,86.2,T', nmea.BAD_ADDRESS),
    ('HCHDT,abc,T', nmea.BAD_FIELD),
    ('HCHDT,361.0,T', nmea.BAD_FIELD),
    ('HCHDT,-1.0,T', nmea.BAD_FIELD),
    ('HCHDT,86.2,M', nmea.BAD_FIELD),          # HDT must say T
    ('HCHDM,86.2,T', nmea.BAD_FIELD),          # HDM must say M
    ('HCHDT,86.2,T,5', nmea.BAD_FIELD),        # too many fields
    ('HCHDG,10.0,1.0,X,,', nmea.BAD_FIELD),    # deviation direction not E/W
    ('HCHDG,10.0,1.0,,,', nmea.BAD_FIELD),     # a value without its direction
    ('HCHDG,10.0,,E,,', nmea.BAD_FIELD),       # a direction without its value
    ('HCHDG,10.0,nan,E,,', nmea.BAD_FIELD),
    ('HCHDT,inf,T', nmea.BAD_FIELD),
    ('HCHDT,,T', nmea.NULL_HEADING),
    ('HCHDG,,,,,', nmea.NULL_HEADING),
])
def test_bad_content_with_a_good_checksum_is_rejected_by_kind(body, kind):
    with pytest.raises(nmea.NmeaError) as info:
        nmea.parse_sentence(nmea.format_sentence(body).decode().rstrip())
    assert info.value.kind == kind


def test_heading_of_360_is_accepted_as_north():
    sentence = nmea.parse_sentence(nmea.format_sentence('HCHDT,360.0,T').decode())
    assert sentence.heading_deg == 360.0


# ----------------------------------------------------------------------------- framing

def test_framer_splits_on_cr_lf_and_handles_any_chunking():
    data = b'$HCHDT,86.2,T*15\r\n$HCHDT,0.9,T*20\r\n'
    whole = nmea.NmeaFramer().feed(data)
    framer = nmea.NmeaFramer()
    bytewise = [line for i in range(len(data)) for line in framer.feed(data[i:i + 1])]
    assert whole == bytewise == ['$HCHDT,86.2,T*15', '$HCHDT,0.9,T*20']
    assert framer.rejects == {}


def test_framer_accepts_lone_cr_or_lf_line_ends():
    data = b'$HCHDT,86.2,T*15\r$HCHDT,0.9,T*20\n'
    assert nmea.NmeaFramer().feed(data) == ['$HCHDT,86.2,T*15', '$HCHDT,0.9,T*20']


def test_82_characters_pass_and_83_are_discarded_without_losing_the_next():
    def sentence_of_length(total):
        body = 'HCHDT,1.0,T'
        body += ',' * (total - len(nmea.format_sentence(body)))
        line = nmea.format_sentence(body)
        assert len(line) == total
        return line

    good = nmea.format_sentence('HCHDT,86.2,T')
    framer = nmea.NmeaFramer()
    lines = framer.feed(sentence_of_length(82) + sentence_of_length(83) + good)
    assert len(lines) == 2 and len(lines[0]) == 80 and lines[1] == good.decode().rstrip()
    assert framer.rejects == {nmea.TOO_LONG: 1}


def test_long_binary_run_then_good_sentence():
    framer = nmea.NmeaFramer()
    junk = bytes(range(256)).replace(b'$', b'').replace(b'\r', b'').replace(b'\n', b'') * 20
    lines = framer.feed(junk + nmea.format_sentence('HCHDT,86.2,T'))
    assert lines == ['$HCHDT,86.2,T*15']
    assert framer.rejects == {nmea.GARBAGE: 1}


def test_binary_byte_inside_a_sentence_discards_it_and_next_is_kept():
    framer = nmea.NmeaFramer()
    lines = framer.feed(b'$HCHDT,8\x926.2,T*15\r\n$HCHDT,0.9,T*20\r\n')
    assert lines == ['$HCHDT,0.9,T*20']
    assert framer.rejects == {nmea.BINARY: 1}


def test_sentence_cut_by_the_next_dollar_is_truncated():
    framer = nmea.NmeaFramer()
    assert framer.feed(b'$HCHDG,27$HCHDT,0.9,T*20\r\n') == ['$HCHDT,0.9,T*20']
    assert framer.rejects == {nmea.TRUNCATED: 1}
    framer.feed(b'$HCHDT,0.')
    framer.reset()                      # the device was lost mid-sentence
    assert framer.rejects[nmea.TRUNCATED] == 2
    assert framer.feed(b'9,T*20\r\n') == []     # the tail of a lost line is not a sentence


def test_decoder_counts_every_reject_kind_and_returns_only_good_sentences():
    seen = []
    decoder = nmea.HeadingDecoder(on_reject=lambda kind, message: seen.append(kind))
    stream = (b'noise\r\n'                                   # garbage
              + b'$HCHDT,86.2,T*16\r\n'                      # bad checksum
              + b'$HCHDT,86.2,T\r\n'                         # missing checksum
              + nmea.format_sentence('GPGGA,1,2') + b'$HC'   # unsupported, truncated
              + nmea.format_sentence('HCHDT,86.2,T')
              + nmea.format_sentence('HCHDT,,T')             # null heading
              + b'$HCHDT,1\xff.0,T*00\r\n'                   # binary
              + nmea.format_sentence('HCHDT,86.2,T' + ',' * 80)  # too long
              + nmea.format_sentence('HCHDT,x,T')            # bad field
              + nmea.format_sentence('HCHDT,0.9,T'))
    headings = [s.heading_deg for s in decoder.feed(stream)]
    assert headings == [pytest.approx(86.2), pytest.approx(0.9)]
    assert decoder.accepted == 2
    expected = {nmea.GARBAGE, nmea.BAD_CHECKSUM, nmea.MISSING_CHECKSUM, nmea.UNSUPPORTED,
                nmea.TRUNCATED, nmea.NULL_HEADING, nmea.BINARY, nmea.TOO_LONG, nmea.BAD_FIELD}
    assert decoder.counts == {kind: 1 for kind in expected}
    assert sorted(seen) == sorted(expected)
    assert set(expected) == set(nmea.REJECT_KINDS) - {nmea.BAD_ADDRESS}


# ----------------------------------------------------------------------------- fuzzing

talkers = st.text(alphabet='ABCDEFGHIJKLMNOPQRSTUVWXYZ', min_size=2, max_size=2)
angles = st.floats(min_value=0.0, max_value=359.9, allow_nan=False)
small = st.floats(min_value=0.0, max_value=30.0, allow_nan=False)


def _num(value, decimals):
    return f'{value:.{decimals}f}'


@st.composite
def heading_bodies(draw):
    talker = draw(talkers)
    decimals = draw(st.integers(0, 3))
    heading = _num(draw(angles), decimals)
    sid = draw(st.sampled_from(['HDG', 'HDM', 'HDT']))
    if sid == 'HDM':
        return f'{talker}HDM,{heading},M'
    if sid == 'HDT':
        return f'{talker}HDT,{heading},T'
    form = draw(st.sampled_from(['full', 'empty', 'short']))
    if form == 'short':
        return f'{talker}HDG,{heading},'
    if form == 'empty':
        return f'{talker}HDG,{heading},,,,'
    dev = f'{_num(draw(small), 1)},{draw(st.sampled_from("EW"))}'
    var = f'{_num(draw(small), 1)},{draw(st.sampled_from("EW"))}'
    return f'{talker}HDG,{heading},{dev},{var}'


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400), st.lists(st.integers(1, 64), max_size=10))
def test_fuzz_random_bytes_never_raise_and_accepted_ones_are_well_formed(data, cuts):
    decoder = nmea.HeadingDecoder()
    position, accepted = 0, []
    for cut in cuts + [len(data)]:
        accepted += decoder.feed(data[position:position + cut])
        position += cut
    accepted += decoder.feed(data[position:])
    for sentence in accepted:
        assert 0.0 <= sentence.heading_deg <= 360.0
    assert decoder.accepted == len(accepted)


@settings(max_examples=300, deadline=None)
@given(heading_bodies())
def test_fuzz_valid_sentences_round_trip(body):
    decoder = nmea.HeadingDecoder()
    [sentence] = decoder.feed(nmea.format_sentence(body))
    assert sentence.sentence_id == body[2:5]
    assert sentence.heading_deg == pytest.approx(float(body.split(',')[1]))
    assert decoder.counts == {}


def _mutations(draw, line):
    kind = draw(st.sampled_from(['substitute', 'insert', 'delete', 'truncate']))
    position = draw(st.integers(0, len(line) - 1))
    byte = draw(st.integers(0, 255))
    if kind == 'substitute':
        return line[:position] + bytes([byte]) + line[position + 1:]
    if kind == 'insert':
        return line[:position] + bytes([byte]) + line[position:]
    if kind == 'delete':
        return line[:position] + line[position + 1:]
    return line[:position]


@st.composite
def corrupted(draw):
    body = draw(heading_bodies())
    line = nmea.format_sentence(body)
    bad = _mutations(draw, line)
    return body, line, bad


@settings(max_examples=1000, deadline=None)
@given(corrupted())
def test_fuzz_a_corrupted_sentence_never_gets_through(case):
    body, line, bad = case
    original = nmea.parse_sentence(line.decode())
    # The line end is added again so that a truncated or merged line is closed as well.
    lines = nmea.NmeaFramer().feed(bad + b'\r\n')
    accepted = []
    for text in lines:
        try:
            accepted.append((text, nmea.parse_sentence(text)))
        except nmea.NmeaError:
            pass
    # Only a mutation that leaves the text between '$' and '*' intact may pass (a deleted
    # CR, a doubled '$' at the start, a hex digit in the other case): never a changed one.
    for text, sentence in accepted:
        assert text[1:text.rindex('*')] == body
        assert sentence == original
    assert len(accepted) <= 1


def test_xor_checksum_cannot_see_two_swapped_characters():
    # The limit of the NMEA checksum, pinned so nobody claims more: every single-byte error
    # is caught (the fuzz test above), a transposition is not.
    swapped = nmea.format_sentence('HCHDT,86.2,T').replace(b'86.2', b'68.2')
    assert nmea.parse_sentence(swapped.decode()).heading_deg == pytest.approx(68.2)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200), heading_bodies(), heading_bodies())
def test_fuzz_junk_never_costs_the_next_good_sentence(junk, first, second):
    decoder = nmea.HeadingDecoder()
    out = decoder.feed(junk + nmea.format_sentence(first) + nmea.format_sentence(second))
    good = [nmea.parse_sentence(nmea.format_sentence(b).decode()) for b in (first, second)]
    assert out[-2:] == good


def test_decoder_takes_a_long_stream_in_chunks():
    """20,000 sentences fed 512 bytes at a time all come out, in order (the decoder's rate
    is not asserted: a figure for a benchmark, not a test)."""
    bodies = ['HCHDG,271.1,10.7,E,12.2,W', 'HCHDT,86.2,T', 'HCHDM,3.4,M', 'HCHDG,45.0,']
    data = b''.join(nmea.format_sentence(bodies[i % 4]) for i in range(20000))
    decoder = nmea.HeadingDecoder()
    out = []
    for offset in range(0, len(data), 512):
        out += decoder.feed(data[offset:offset + 512])
    assert len(out) == 20000
    expected = [nmea.parse_sentence(nmea.format_sentence(b).decode()) for b in bodies]
    assert out[:4] == expected and out[-4:] == expected

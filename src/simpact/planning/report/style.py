"""The report page's stylesheet and its one script (the flip-books); no asset is loaded from anywhere."""

CSS = """
body{font-family:system-ui,sans-serif;margin:1.5em auto;max-width:1400px;padding:0 1em;color:#222;line-height:1.35}
h1{font-size:1.4em} h2{font-size:1.25em;border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.8em}
h3{font-size:1.08em;margin:1.2em 0 .4em} h4{font-size:.95em;margin:.6em 0 .3em}
nav a{margin-right:.8em}
.step{border:1px solid #ddd;border-radius:6px;padding:.6em .8em;margin:.8em 0}
.ok{border-left:6px solid #2a2} .bad{color:#b22} .step.bad{border-left:6px solid #c33;color:inherit}
.none{border-left:6px solid #999} .chosen{box-shadow:0 0 0 3px #36c}
.good{color:#171} .muted{color:#666}
.shots{display:flex;flex-wrap:wrap;gap:6px;align-items:flex-start}
figure{margin:0;font-size:.75em;text-align:center}
img.shot{width:160px;border:1px solid #ccc} img.thumb{width:120px;border:1px solid #ccc}
img.wide{width:320px;border:1px solid #ccc} img.plot{max-width:100%;height:auto}
figure.plot{margin:.4em 0;text-align:left}
.anim{width:160px;aspect-ratio:4/3;border:1px solid #ccc;background:#eee}
.anim img{width:100%;height:100%;object-fit:contain}
table{border-collapse:collapse;font-size:.85em;margin:.4em 0;max-width:100%}
td,th{border:1px solid #ccc;padding:3px 7px;text-align:left;vertical-align:top;overflow-wrap:break-word}
table.kv td:first-child{white-space:nowrap;color:#444} table.kv thead{display:none}
table.summary{font-size:.8em} table.summary td:first-child,.nw{white-space:nowrap}
table.summary td:nth-last-child(2){min-width:14em}
th{overflow-wrap:normal}
mark{background:#ffe58a}
code{font-size:.92em;background:#f6f6f6} pre{font-size:.8em;background:#f6f6f6}
pre{white-space:pre-wrap;overflow-wrap:anywhere;max-height:480px;overflow:auto;padding:.5em;border:1px solid #eee}
details.call{border:1px solid #e3e3e3;border-radius:4px;margin:.3em 0;padding:.2em .5em}
details.call>summary{cursor:pointer;font-size:.88em}
.tag{display:inline-block;padding:0 .5em;border-radius:3px;background:#eee;margin-right:.4em;font-size:.85em}
"""

# A flip-book cycles through the screenshots already on the page (no image is embedded twice).
SCRIPT = """
document.querySelectorAll('.flip').forEach(function (strip) {
  var box = strip.querySelector('.anim');
  var srcs = Array.prototype.map.call(strip.querySelectorAll('img.shot'), function (i) { return i.src; });
  if (!box || srcs.length < 2) return;
  var img = document.createElement('img');
  img.alt = 'flip-book frame';
  img.src = srcs[0];
  box.appendChild(img);
  var k = 0;
  setInterval(function () { k = (k + 1) % srcs.length; img.src = srcs[k]; }, 700);
});
"""
